// Read-only connections of the Query service. A MapStore serialises the calls on its one
// connection, so concurrent queries each lease a connection of their own (SQLite WAL: readers
// never wait for the writer nor for each other).
//
// Thread safety: Lease() may be called from any thread; it blocks while every connection is
// leased. A Lease returns its connection when destroyed.
#ifndef HYBRIDMAP_ENGINE_READER_POOL_H_
#define HYBRIDMAP_ENGINE_READER_POOL_H_

#include <memory>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "storage/map_store.h"

namespace hybridmap::engine {

inline constexpr int kDefaultQueryReaders = 4;

class QueryReaderPool {
 public:
  class Lease {
   public:
    Lease(QueryReaderPool* pool, storage::MapStore* store) : pool_(pool), store_(store) {}
    ~Lease();
    Lease(Lease&& other) noexcept : pool_(other.pool_), store_(other.store_) {
      other.store_ = nullptr;
    }
    Lease(const Lease&) = delete;
    Lease& operator=(const Lease&) = delete;
    Lease& operator=(Lease&&) = delete;
    storage::MapStore& operator*() const { return *store_; }
    storage::MapStore* operator->() const { return store_; }

   private:
    QueryReaderPool* pool_;
    storage::MapStore* store_;
  };

  // Opens `connections` read-only connections through `store`.
  static absl::StatusOr<std::unique_ptr<QueryReaderPool>> Open(
      const storage::MapStoreBackend& store, int connections);
  // A pool over one connection owned elsewhere (tests, or a daemon without a path).
  explicit QueryReaderPool(storage::MapStore* shared);

  Lease Acquire();

 private:
  QueryReaderPool() = default;
  void Release(storage::MapStore* store);

  std::vector<std::unique_ptr<storage::MapStore>> owned_;
  absl::Mutex mu_;
  std::vector<storage::MapStore*> idle_ ABSL_GUARDED_BY(mu_);
};

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_READER_POOL_H_
