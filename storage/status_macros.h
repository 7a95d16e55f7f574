// Early-return helpers for absl::Status / absl::StatusOr, private to the storage backends.
#ifndef HYBRIDMAP_STORAGE_STATUS_MACROS_H_
#define HYBRIDMAP_STORAGE_STATUS_MACROS_H_

#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

#define STORAGE_CONCAT_INNER_(a, b) a##b
#define STORAGE_CONCAT_(a, b) STORAGE_CONCAT_INNER_(a, b)

// Returns the status from the enclosing function when it is not OK.
#define STORAGE_RETURN_IF_ERROR(expr)                  \
  do {                                                 \
    const ::absl::Status storage_status_ = (expr);     \
    if (!storage_status_.ok()) return storage_status_; \
  } while (false)

// `STORAGE_ASSIGN_OR_RETURN(auto x, F());` declares x from an OK StatusOr or returns its status.
#define STORAGE_ASSIGN_OR_RETURN(lhs, expr) \
  STORAGE_ASSIGN_OR_RETURN_IMPL_(STORAGE_CONCAT_(storage_statusor_, __LINE__), lhs, expr)
#define STORAGE_ASSIGN_OR_RETURN_IMPL_(var, lhs, expr) \
  auto var = (expr);                                   \
  if (!var.ok()) return std::move(var).status();       \
  lhs = std::move(var).value()

#endif  // HYBRIDMAP_STORAGE_STATUS_MACROS_H_
