#include "engine/reader_pool.h"

#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace hybridmap::engine {

QueryReaderPool::Lease::~Lease() {
  if (store_ != nullptr) pool_->Release(store_);
}

absl::StatusOr<std::unique_ptr<QueryReaderPool>> QueryReaderPool::Open(
    const storage::MapStoreBackend& store, int connections) {
  if (connections < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("query reader connections ", connections, " must be >= 1"));
  }
  std::unique_ptr<QueryReaderPool> pool(new QueryReaderPool());
  for (int i = 0; i < connections; ++i) {
    absl::StatusOr<std::unique_ptr<storage::MapStore>> reader = store.OpenReader();
    if (!reader.ok()) return reader.status();
    pool->idle_.push_back(reader->get());
    pool->owned_.push_back(std::move(*reader));
  }
  return pool;
}

QueryReaderPool::QueryReaderPool(storage::MapStore* shared) { idle_.push_back(shared); }

QueryReaderPool::Lease QueryReaderPool::Acquire() {
  absl::MutexLock lock(&mu_);
  mu_.Await(absl::Condition(
      +[](std::vector<storage::MapStore*>* idle) { return !idle->empty(); }, &idle_));
  storage::MapStore* store = idle_.back();
  idle_.pop_back();
  return Lease(this, store);
}

void QueryReaderPool::Release(storage::MapStore* store) {
  absl::MutexLock lock(&mu_);
  idle_.push_back(store);
}

}  // namespace hybridmap::engine
