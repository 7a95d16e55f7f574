// The registration methods a map may use, by the names the wire, the store, the daemon's config
// and the CLI use: the one table of them. mapping::RegistrationMethod's values index it.
#ifndef HYBRIDMAP_CORE_REGISTRATION_METHODS_H_
#define HYBRIDMAP_CORE_REGISTRATION_METHODS_H_

#include <cstddef>
#include <iterator>

namespace hybridmap::core {

inline constexpr const char* kRegistrationMethodNames[] = {"ndt", "icp", "gicp"};
inline constexpr size_t kRegistrationMethodCount = std::size(kRegistrationMethodNames);
// A new map's method when its creator names none (the first paper's).
inline constexpr const char* kDefaultRegistrationMethod = kRegistrationMethodNames[0];

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_REGISTRATION_METHODS_H_
