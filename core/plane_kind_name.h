// The name of a structure plane's kind, as the exports and the web API write it.
#ifndef HYBRIDMAP_CORE_PLANE_KIND_NAME_H_
#define HYBRIDMAP_CORE_PLANE_KIND_NAME_H_

#include "core/hybrid_map.h"

namespace hybridmap::core {

// "floor", "ceiling", "wall".
inline const char* PlaneKindName(PlaneKind kind) {
  switch (kind) {
    case PlaneKind::kFloor:
      return "floor";
    case PlaneKind::kCeiling:
      return "ceiling";
    case PlaneKind::kWall:
      return "wall";
  }
  return "plane";
}

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_PLANE_KIND_NAME_H_
