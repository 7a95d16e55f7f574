// Recognition: VFH candidates, a yaw × position search on an occupancy grid, 2-D ICP, and a
// joint verification of the hypotheses that explain one cluster.
#include <pcl/features/vfh.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <unordered_set>

#include "core/pose.h"
#include "mapping/geometry/point_index.h"
#include "mapping/geometry/voxel.h"
#include "mapping/hybrid/internal.h"
#include "mapping/internal/pcl_util.h"

namespace hybridmap::mapping::internal {
namespace {

using Cloud = pcl::PointCloud<pcl::PointXYZ>;

constexpr double kCoarseCellM = 0.05;   // occupancy grid of the position search
constexpr double kPositionStepM = 0.1;  // two cells
constexpr double kCoarseSampleLeafM = 0.08;
constexpr double kFineSampleLeafM = 0.05;
constexpr int kHypothesesPerModel = 4;  // per place the model could stand in the cluster
constexpr int kMaxPlacesPerModel = 2;
// Search thresholds (× min_model_coverage × the model's coarse samples): a cluster, and what
// the selected objects leave of it (an object its neighbours partly hide from the viewpoints).
constexpr double kClusterHits = 0.8;
constexpr double kResidualHits = 0.5;
// Two models at one place whose scores are this close are a near tie (a cupboard or a bookcase
// in a row of bookcases): each is tried with what the search finds in the rest of the cluster.
constexpr double kNearTie = 0.9;
constexpr double kBoxMarginM = 0.05;    // a point "in the model's box"
constexpr double kSpillMarginM = 0.15;  // unexplained points this close speak against it
constexpr double kMaxSpillFraction = 0.2;
constexpr double kLoosePrecision = 0.6;   // greedy selection; strict check afterwards
constexpr double kOcclusionCellM = 0.08;  // voxels of the map that occlude model samples
constexpr double kLeastPrecisionForOcclusion = 0.2;

// Placements closer than this to a kept one (position, and yaw within kDistinctYawRad) are the
// same pose (Search).
constexpr double kDistinctPoseM = 0.3;
constexpr double kDistinctYawRad = 0.6;
// Normals of a model's fine samples: the plane of its dense samples within this radius (at
// least kMinNormalNeighbours of them, else +z).
constexpr double kModelNormalRadiusM = 0.03;
constexpr int kMinNormalNeighbours = 3;
// Coverage: the z-buffer's pixel is this many fine sample spacings at the viewpoint's distance
// (at least kMinViewDistanceM); samples whose chance of a return is below kMinReturnChance do
// not count as seen.
constexpr double kPixelSampleLeaves = 1.5;
constexpr float kMinViewDistanceM = 0.5f;
constexpr float kMinReturnChance = 0.05f;
// Clusters of fewer points are not recognised.
constexpr size_t kMinRecognitionPoints = 10;
// The cluster's VFH is taken from this far above the centre of its box.
constexpr float kVfhViewHeightM = 3.0f;
// Size gate: a model shorter than this fraction of the cluster's height is not a candidate.
constexpr float kMinModelHeightFraction = 0.3f;
// A cluster is one object's size when its half diagonal exceeds a model's footprint radius by
// at most this; its candidates are then only the nearest VFH ones (and box matches).
constexpr double kSingleObjectSlackM = 0.25;
constexpr double kOccupancyMarginM = 0.3;  // around the points of the position search's grid
// Selection: an object explains at least half the minimum cluster size of points no other
// takes, and never fewer than kMinNewPointsFloor; rounds of selection and re-check.
constexpr int kMinNewPointsFloor = 10;
constexpr int kSelectionRounds = 10;
constexpr int kRecheckRounds = 5;
// An object's confidence is its precision once the coverage reaches this.
constexpr double kFullConfidenceCoverage = 0.8;

struct ModelData {
  const RecognitionModel* model = nullptr;
  Points coarse, fine;
  Points fine_normals;  // unit surface normals of `fine` (sign arbitrary)
  // Dense surface samples, model frame: nearest-sample queries of every hypothesis' scoring
  // (nanoflann; PCL's KdTreeFLANN enters an OpenMP region per query).
  PointIndex index;
  Eigen::Vector3f lo, hi;
  float radius_xy = 0;  // half the diagonal of the footprint
};

// Pose of an upright model: p_map = R(yaw) p_model + (x, y, z).
struct Planar {
  double x = 0, y = 0, z = 0, yaw = 0;
  Eigen::Vector3f Apply(const Eigen::Vector3f& p) const {
    const float c = std::cos(yaw), s = std::sin(yaw);
    return {c * p.x() - s * p.y() + static_cast<float>(x),
            s * p.x() + c * p.y() + static_cast<float>(y), p.z() + static_cast<float>(z)};
  }
  Eigen::Vector3f Inverse(const Eigen::Vector3f& p) const {
    const float c = std::cos(yaw), s = std::sin(yaw);
    const float dx = p.x() - static_cast<float>(x), dy = p.y() - static_cast<float>(y);
    return {c * dx + s * dy, -s * dx + c * dy, p.z() - static_cast<float>(z)};
  }
};

// A wall as an occluder: its plane and the extent of its outline along the wall and in height.
struct Wall {
  Eigen::Vector3f n;  // unit normal
  float d = 0;        // n·p + d = 0
  Eigen::Vector3f u;  // along the wall
  float u_lo = 0, u_hi = 0, z_lo = 0, z_hi = 0;
  // Whether the segment a → b crosses the wall.
  bool Blocks(const Eigen::Vector3f& a, const Eigen::Vector3f& b) const {
    const float da = n.dot(a) + d, db = n.dot(b) + d;
    if (da * db >= 0) return false;
    const Eigen::Vector3f x = a + (da / (da - db)) * (b - a);
    const float ux = u.dot(x);
    return ux >= u_lo && ux <= u_hi && x.z() >= z_lo && x.z() <= z_hi;
  }
};

struct Hypothesis {
  const ModelData* model = nullptr;
  Planar pose;
  double coverage = 0;
  std::vector<int> explained;  // cluster indices within fitness distance of the model
  std::vector<float> sq_dist;  // of `explained`
  std::vector<int> in_box, in_spill;
  double vfh_distance = 0;
  // How far the placed model reaches past a wall plane (inside its outline) that its centre
  // stands in front of: walls are solid, so a pose that puts the model into one is wrong.
  double wall_penetration = 0;
  int trace_slot = -1;  // index in RecognitionTrace::hypotheses
};

// Dilated occupancy of the cluster on a dense grid.
class Occupancy {
 public:
  Occupancy(const Points& pts, double cell, double margin) : cell_(cell) {
    lo_ = Eigen::Vector3f::Constant(1e9f);
    Eigen::Vector3f hi = -lo_;
    for (const Eigen::Vector3f& p : pts) {
      lo_ = lo_.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
    lo_ -= Eigen::Vector3f::Constant(margin);
    hi += Eigen::Vector3f::Constant(margin);
    for (int k = 0; k < 3; ++k) dim_[k] = static_cast<int>((hi[k] - lo_[k]) / cell) + 1;
    cells_.assign(static_cast<size_t>(dim_[0]) * dim_[1] * dim_[2], 0);
    for (const Eigen::Vector3f& p : pts) {
      const Eigen::Vector3i c = CellOf(p);
      for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) Set(c + Eigen::Vector3i(dx, dy, dz));
    }
  }
  Eigen::Vector3i CellOf(const Eigen::Vector3f& p) const {
    return ((p - lo_) / cell_).array().floor().cast<int>();
  }
  bool At(const Eigen::Vector3i& c) const {
    if ((c.array() < 0).any() || c.x() >= dim_[0] || c.y() >= dim_[1] || c.z() >= dim_[2]) {
      return false;
    }
    return cells_[(static_cast<size_t>(c.z()) * dim_[1] + c.y()) * dim_[0] + c.x()] != 0;
  }

 private:
  void Set(const Eigen::Vector3i& c) {
    if ((c.array() < 0).any() || c.x() >= dim_[0] || c.y() >= dim_[1] || c.z() >= dim_[2]) return;
    cells_[(static_cast<size_t>(c.z()) * dim_[1] + c.y()) * dim_[0] + c.x()] = 1;
  }
  double cell_;
  Eigen::Vector3f lo_;
  int dim_[3];
  std::vector<char> cells_;
};

// Fraction of the smaller footprint (x-y, 5 cm grid) that lies inside the other's footprint, when
// their height ranges overlap by more than half the smaller height; else 0.
double Overlap(const Hypothesis& a, const Hypothesis& b) {
  const ModelData& ma = *a.model;
  const ModelData& mb = *b.model;
  const double ha = ma.hi.z() - ma.lo.z(), hb = mb.hi.z() - mb.lo.z();
  const bool a_small = (ma.hi - ma.lo).head<2>().prod() <= (mb.hi - mb.lo).head<2>().prod();
  const Hypothesis& s = a_small ? a : b;
  const Hypothesis& l = a_small ? b : a;
  const double z_overlap = std::min(a.pose.z + ma.hi.z(), b.pose.z + mb.hi.z()) -
                           std::max(a.pose.z + ma.lo.z(), b.pose.z + mb.lo.z());
  if (z_overlap < 0.5 * std::min(ha, hb)) return 0;
  int inside = 0, total = 0;
  const float step = 0.05f;
  for (float x = s.model->lo.x(); x <= s.model->hi.x(); x += step) {
    for (float y = s.model->lo.y(); y <= s.model->hi.y(); y += step) {
      const Eigen::Vector3f q = l.pose.Inverse(s.pose.Apply(Eigen::Vector3f(x, y, 0)));
      ++total;
      inside += (q.x() >= l.model->lo.x() && q.x() <= l.model->hi.x() && q.y() >= l.model->lo.y() &&
                 q.y() <= l.model->hi.y())
                    ? 1
                    : 0;
    }
  }
  return total ? static_cast<double>(inside) / total : 0;
}
constexpr double kMaxFootprintOverlap = 0.3;

double SignatureDistance(const VfhSignature& a, const VfhSignature& b) {
  double d = 0;
  for (int i = 0; i < kVfhBins; ++i) d += std::abs(a[i] - b[i]);
  return d;
}

// A wall of the pass's structure as an occluder: unit normal, and its outline's extent along the
// wall and in height.
Wall WallOf(const core::StructurePlane& p) {
  Wall w;
  w.n = p.coefficients.head<3>().cast<float>().normalized();
  w.d = static_cast<float>(p.coefficients(3) / p.coefficients.head<3>().norm());
  w.u = Eigen::Vector3f(-w.n.y(), w.n.x(), 0).normalized();
  w.u_lo = w.z_lo = std::numeric_limits<float>::max();
  w.u_hi = w.z_hi = -w.u_lo;
  for (const Eigen::Vector3f& q : p.outline) {
    w.u_lo = std::min(w.u_lo, w.u.dot(q));
    w.u_hi = std::max(w.u_hi, w.u.dot(q));
    w.z_lo = std::min(w.z_lo, q.z());
    w.z_hi = std::max(w.z_hi, q.z());
  }
  return w;
}

// Unit normals of `fine` (sign arbitrary): the least-squares plane of the `dense` samples within
// kModelNormalRadiusM, +z where fewer than kMinNormalNeighbours are that close.
Points SampleNormals(const Points& dense, const Points& fine) {
  // Library load only: the full radius search stays PCL's.
  const Cloud::Ptr cloud = ToPcl(dense);
  pcl::KdTreeFLANN<pcl::PointXYZ> dense_tree;
  dense_tree.setInputCloud(cloud);
  Points normals;
  std::vector<int> nidx;
  std::vector<float> nd2;
  for (const Eigen::Vector3f& p : fine) {
    pcl::PointXYZ q;
    q.getVector3fMap() = p;
    Eigen::Vector3f normal = Eigen::Vector3f::UnitZ();
    if (dense_tree.radiusSearch(q, kModelNormalRadiusM, nidx, nd2) >= kMinNormalNeighbours) {
      Eigen::Vector3f mean = Eigen::Vector3f::Zero();
      for (int i : nidx) mean += dense[i];
      mean /= static_cast<float>(nidx.size());
      Eigen::Matrix3f cov = Eigen::Matrix3f::Zero();
      for (int i : nidx) {
        const Eigen::Vector3f e = dense[i] - mean;
        cov += e * e.transpose();
      }
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3f> es(cov);
      normal = es.eigenvectors().col(0);
    }
    normals.push_back(normal);
  }
  return normals;
}

// Box of `points` ([1e9, -1e9] when empty).
void BoundsOf(const Points& points, Eigen::Vector3f* lo, Eigen::Vector3f* hi) {
  *lo = Eigen::Vector3f::Constant(1e9f);
  *hi = -*lo;
  for (const Eigen::Vector3f& p : points) {
    *lo = lo->cwiseMin(p);
    *hi = hi->cwiseMax(p);
  }
}

// The search structures of one library model (see ModelData).
std::unique_ptr<ModelData> MakeModelData(const RecognitionModel& rm) {
  auto m = std::make_unique<ModelData>();
  m->model = &rm;
  m->coarse = Downsample(rm.surface_points, kCoarseSampleLeafM);
  m->fine = Downsample(rm.surface_points, kFineSampleLeafM);
  m->index.Build(rm.surface_points);
  m->fine_normals = SampleNormals(rm.surface_points, m->fine);
  BoundsOf(rm.surface_points, &m->lo, &m->hi);
  m->radius_xy = 0.5f * (m->hi - m->lo).head<2>().norm();
  return m;
}

// A placement of a model's coarse samples on the cluster's occupancy grid (Search).
struct Placement {
  int hits;
  double x, y, yaw;
};

// The best distinct poses per place among `placements` (best first): a place is where the
// first (best) pose of it stands; a pose overlapping a place's first one as two objects may not
// (kMaxFootprintOverlap) is of that place, else it opens the next place. At most `places` places
// of kHypothesesPerModel poses each.
std::vector<Hypothesis> DistinctPoses(const ModelData& m, int places,
                                      const std::vector<Placement>& placements, double floor_z) {
  std::vector<Hypothesis> out;
  std::vector<const Hypothesis*> first;  // of each place, in `out` (reserved: no reallocation)
  std::vector<int> at_place;
  out.reserve(static_cast<size_t>(kHypothesesPerModel) * places);
  for (const Placement& c : placements) {
    bool near = false;
    for (const Hypothesis& h : out) {
      const double dyaw = std::abs(core::WrapAngle(c.yaw - h.pose.yaw));
      if (std::hypot(c.x - h.pose.x, c.y - h.pose.y) < kDistinctPoseM && dyaw < kDistinctYawRad) {
        near = true;
      }
    }
    if (near) continue;
    Hypothesis h;
    h.model = &m;
    h.pose = {c.x, c.y, floor_z, c.yaw};
    int place = places == 1 && !first.empty() ? 0 : -1;  // one place: any distinct pose
    for (size_t k = 0; k < first.size() && place < 0; ++k) {
      if (Overlap(h, *first[k]) > kMaxFootprintOverlap) place = static_cast<int>(k);
    }
    if (place < 0) {
      if (static_cast<int>(first.size()) >= places) continue;
      place = static_cast<int>(first.size());
      at_place.push_back(0);
      out.push_back(h);
      first.push_back(&out.back());
    } else {
      if (at_place[place] >= kHypothesesPerModel) continue;
      out.push_back(h);
    }
    ++at_place[place];
    if (static_cast<int>(out.size()) >= kHypothesesPerModel * places) break;
  }
  return out;
}

// A cluster of several objects (a row of bookcases, a desk with its chair) has room for the
// model in several places: hypotheses for each, so the best ones are not all in one place.
int PlacesFor(const ModelData& m, const Eigen::Vector3f& size) {
  return static_cast<int>(std::clamp(std::floor(static_cast<double>(size.x() * size.y()) /
                                                std::max(1e-3f, (m.hi - m.lo).head<2>().prod())),
                                     1.0, static_cast<double>(kMaxPlacesPerModel)));
}

// The truncated quadratic of the wall penetration, 1 − p²/T² (0 from T on): a model reaching
// the fitness distance into a wall is not selected; one touching it (its back against the
// wall, within the pose's error) hardly loses.
double WallFactor(const Hypothesis& h, double fitness_distance) {
  const double r = h.wall_penetration / fitness_distance;
  return std::max(0.0, 1 - r * r);
}

struct Counts {
  int explained = 0, box = 0, spill = 0;
  double rmse = 0;
  double Precision() const { return box ? static_cast<double>(explained) / box : 0; }
  // The truncated quadratic (MSAC) fitness of the points in the model's box: the mean of
  // 1 − d²/T² (T = the fitness distance, 0 beyond): how many points the model explains and how
  // closely. A model of the wrong shape (a cabinet inside a barrel) explains points only loosely.
  double Fitness(double fitness_distance) const {
    return Precision() * (1 - rmse * rmse / (fitness_distance * fitness_distance));
  }
};

// Counts of a hypothesis given which cluster points others explain (`owner` != self).
Counts CountFor(const Hypothesis& h, int self, const std::vector<int>& owner) {
  Counts c;
  double sum = 0;
  for (size_t k = 0; k < h.explained.size(); ++k) {
    const int o = owner[h.explained[k]];
    if (o >= 0 && o != self) continue;
    ++c.explained;
    sum += h.sq_dist[k];
  }
  for (int i : h.in_box) c.box += (owner[i] < 0 || owner[i] == self) ? 1 : 0;
  for (int i : h.in_spill) c.spill += owner[i] < 0 ? 1 : 0;
  c.rmse = c.explained ? std::sqrt(sum / c.explained) : 0;
  return c;
}

// The fewest points an object must explain that no other selected one does.
int MinNewPoints(const HybridOptions& o) {
  return std::max(kMinNewPointsFloor, EffectiveMinClusterPoints(o) / 2);
}

// The joint selection of the hypotheses that explain one cluster: greedy by score (each taking
// the points no earlier one explains), then a strict check of each against the others' claims;
// the rejected ones are banned and the selection redone.
class Selection {
 public:
  Selection(const std::vector<Hypothesis>& hyps, size_t cluster_points, const HybridOptions& o)
      : hyps_(hyps), o_(o), min_new_(MinNewPoints(o)), owner_(cluster_points, -1) {}

  // The selection with `forced` (if >= 0) taken first; returns the selection's total score.
  double Select(int forced);
  // The accepted hypotheses the checks did not ban, in selection order.
  std::vector<int> Survivors() const;
  // The hypothesis that claims each cluster point (-1: none), banned ones included.
  const std::vector<int>& owner() const { return owner_; }
  // Whether a surviving hypothesis explains cluster point `i`.
  bool Explains(size_t i) const { return owner_[i] >= 0 && !banned_[owner_[i]]; }
  // Survivors and the hypotheses of other models at their place (footprint overlap) that score
  // at least kNearTie of theirs on the whole cluster, each once.
  std::vector<int> NearTies() const;
  // The ranking score given `claims` (explained × coverage × fitness × wall factor); 0 when the
  // hypothesis fails the loose gates.
  double ScoreOf(int k, const std::vector<int>& claims) const;

 private:
  // The best-scoring hypothesis neither accepted nor banned that overlaps no accepted one; -1
  // when none scores above 0.
  int BestNext() const;
  void Claim(int k);
  void RebuildOwner();
  // Strict check of every accepted one against the others' claims; bans the ones that fail and
  // returns whether one did.
  bool Verify();

  const std::vector<Hypothesis>& hyps_;
  const HybridOptions& o_;
  const int min_new_;
  std::vector<char> banned_;
  std::vector<int> accepted_;
  std::vector<int> owner_;
};

double Selection::ScoreOf(int k, const std::vector<int>& claims) const {
  const double fd = o_.fitness_distance_m;
  const Counts c = CountFor(hyps_[k], k, claims);
  if (c.explained < min_new_ || c.box == 0) return 0.0;
  if (c.Precision() < kLoosePrecision || c.rmse > o_.max_fitness_rmse_m) return 0.0;
  return c.explained * hyps_[k].coverage * c.Fitness(fd) * WallFactor(hyps_[k], fd);
}

int Selection::BestNext() const {
  int best = -1;
  double best_score = 0;
  for (size_t k = 0; k < hyps_.size(); ++k) {
    if (banned_[k] || std::find(accepted_.begin(), accepted_.end(), k) != accepted_.end()) {
      continue;
    }
    bool overlaps = false;
    for (int a : accepted_)
      overlaps = overlaps || Overlap(hyps_[k], hyps_[a]) > kMaxFootprintOverlap;
    if (overlaps) continue;
    const double score = ScoreOf(static_cast<int>(k), owner_);
    if (score > best_score) {
      best_score = score;
      best = static_cast<int>(k);
    }
  }
  return best;
}

void Selection::Claim(int k) {
  accepted_.push_back(k);
  for (int i : hyps_[k].explained) {
    if (owner_[i] < 0) owner_[i] = k;
  }
}

void Selection::RebuildOwner() {
  std::fill(owner_.begin(), owner_.end(), -1);
  for (int k : accepted_) {
    if (banned_[k]) continue;
    for (int i : hyps_[k].explained) {
      if (owner_[i] < 0) owner_[i] = k;
    }
  }
}

bool Selection::Verify() {
  bool rejected = false;
  for (int k : accepted_) {
    if (banned_[k]) continue;
    const Counts c = CountFor(hyps_[k], k, owner_);
    if (c.Precision() < o_.min_explained_fraction ||
        c.Fitness(o_.fitness_distance_m) < o_.min_fitness_score ||
        c.spill > kMaxSpillFraction * c.explained) {
      banned_[k] = 1;
      rejected = true;
    }
  }
  return rejected;
}

double Selection::Select(int forced) {
  banned_.assign(hyps_.size(), 0);
  for (int round = 0; round < kSelectionRounds; ++round) {
    accepted_.clear();
    std::fill(owner_.begin(), owner_.end(), -1);
    if (forced >= 0 && !banned_[forced]) Claim(forced);
    for (int best = BestNext(); best >= 0; best = BestNext()) Claim(best);
    if (!Verify()) break;
  }
  // The last verification may have banned some: re-check the survivors without them.
  for (int pass = 0; pass < kRecheckRounds; ++pass) {
    RebuildOwner();
    if (!Verify()) break;
  }
  RebuildOwner();
  double total = 0;
  for (int k : accepted_) total += banned_[k] ? 0.0 : ScoreOf(k, owner_);
  return total;
}

std::vector<int> Selection::Survivors() const {
  std::vector<int> out;
  for (int k : accepted_) {
    if (!banned_[k]) out.push_back(k);
  }
  return out;
}

std::vector<int> Selection::NearTies() const {
  std::vector<int> tied;
  const std::vector<int> none(owner_.size(), -1);
  const std::vector<int> first = Survivors();
  for (int a : first) {
    const double sa = ScoreOf(a, none);
    for (size_t k = 0; k < hyps_.size(); ++k) {
      if (hyps_[k].model == hyps_[a].model || Overlap(hyps_[k], hyps_[a]) <= kMaxFootprintOverlap ||
          std::find(first.begin(), first.end(), static_cast<int>(k)) != first.end()) {
        continue;
      }
      if (ScoreOf(static_cast<int>(k), none) < kNearTie * sa) continue;
      if (std::find(tied.begin(), tied.end(), a) == tied.end()) tied.push_back(a);
      tied.push_back(static_cast<int>(k));
    }
  }
  return tied;
}

// What the search places models in: the cluster, or what the selection leaves of it.
struct SearchTarget {
  explicit SearchTarget(const Points& p)
      : points(p), occupancy(p, kCoarseCellM, kOccupancyMarginM) {
    BoundsOf(p, &lo, &hi);
    index.Build(p);
  }
  const Points& points;
  PointIndex index;
  Occupancy occupancy;
  Eigen::Vector3f lo, hi;
};

// A candidate model and its VFH distance to the cluster.
using Candidate = std::pair<double, const ModelData*>;

// One cluster under recognition: the whole cluster (every hypothesis is scored against it), the
// floor it stands on, and the hypotheses that passed the coverage gate so far.
struct ClusterWork {
  const SearchTarget& whole;
  double floor_z;
  RecognitionTrace* trace;
  std::vector<Hypothesis> hyps;
};

// Appends `h` to the trace (`kept`: it passed the coverage gate); returns its slot.
int RecordHypothesis(const Hypothesis& h, bool kept, size_t cluster_points, const HybridOptions& o,
                     RecognitionTrace* trace) {
  RecognitionTrace::Hypothesis t;
  t.model_id = h.model->model->id;
  t.x = h.pose.x;
  t.y = h.pose.y;
  t.yaw = h.pose.yaw;
  t.coverage = h.coverage;
  t.wall_penetration = h.wall_penetration;
  const Counts c = CountFor(h, 0, std::vector<int>(cluster_points, -1));
  t.rmse = c.rmse;
  t.fitness = c.Fitness(o.fitness_distance_m);
  t.explained = c.explained;
  t.in_box = c.box;
  t.spill = c.spill - c.explained;
  t.kept = kept;
  const int slot = static_cast<int>(trace->hypotheses.size());
  trace->hypotheses.push_back(t);
  return slot;
}

// VFH of the cluster's points that have a normal, seen from above the centre of [lo, hi].
VfhSignature ClusterSignature(const Points& cluster, const Points& normals,
                              const Eigen::Vector3f& lo, const Eigen::Vector3f& hi) {
  Points kept, kept_n;
  for (size_t i = 0; i < cluster.size(); ++i) {
    if (!std::isfinite(normals[i].x())) continue;
    kept.push_back(cluster[i]);
    kept_n.push_back(normals[i]);
  }
  const Eigen::Vector3f centre = 0.5f * (lo + hi);
  return ComputeVfh(kept, kept_n, centre + Eigen::Vector3f(0, 0, kVfhViewHeightM));
}

// The object a selected hypothesis stands for (`c`: its counts in the final selection).
core::ObjectInstance MakeObject(const Hypothesis& h, const Counts& c, uint64_t cluster_id) {
  core::ObjectInstance obj;
  obj.model_id = h.model->model->id;
  obj.class_name = h.model->model->class_name;
  obj.pose.translation = Eigen::Vector3d(h.pose.x, h.pose.y, h.pose.z);
  obj.pose.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(h.pose.yaw, Eigen::Vector3d::UnitZ()));
  obj.size = h.model->model->size_m.cast<double>();
  const double precision = c.box ? static_cast<double>(c.explained) / c.box : 0;
  obj.confidence =
      std::clamp(precision * std::min(1.0, h.coverage / kFullConfidenceCoverage), 0.0, 1.0);
  obj.fitness_rmse_m = c.rmse;
  obj.cluster_id = cluster_id;
  Eigen::Vector3d bmin = Eigen::Vector3d::Constant(1e18), bmax = -bmin;
  for (int corner = 0; corner < 8; ++corner) {
    const RecognitionModel& rm = *h.model->model;
    const Eigen::Vector3f q((corner & 1) ? rm.bounds_max.x() : rm.bounds_min.x(),
                            (corner & 2) ? rm.bounds_max.y() : rm.bounds_min.y(),
                            (corner & 4) ? rm.bounds_max.z() : rm.bounds_min.z());
    const Eigen::Vector3d p = h.pose.Apply(q).cast<double>();
    bmin = bmin.cwiseMin(p);
    bmax = bmax.cwiseMax(p);
  }
  obj.bbox_min = bmin;
  obj.bbox_max = bmax;
  return obj;
}

// What the viewpoints see of a placed model's fine samples (Score).
struct Visibility {
  std::vector<char> visible;  // some viewpoint sees the sample (all, without viewpoints)
  std::vector<float> chance;  // the largest chance of a return near it (1 without viewpoints)
  // Each viewpoint in range and not behind a wall, with the samples it sees and their chance.
  std::vector<std::pair<const Eigen::Vector3f*, std::vector<std::pair<int, float>>>> seen_from;
};

// The visible samples of `placed` with a cluster point (`index`) within the fitness distance
// (sqrt(fd2)): their count, marked in `covered_at`; `missing` gets the returns the uncovered
// visible ones should have had.
int CountCovered(const Points& placed, const Visibility& seen, const PointIndex& index, float fd2,
                 std::vector<char>* covered_at, double* missing) {
  size_t nearest = 0;
  float nearest_sq = 0.0f;
  int covered = 0;
  *missing = 0;
  for (size_t i = 0; i < placed.size(); ++i) {
    if (!seen.visible[i]) continue;
    if (index.Nearest(placed[i], fd2, &nearest, &nearest_sq)) {
      ++covered;
      (*covered_at)[i] = 1;
    } else {
      *missing += seen.chance[i];
    }
  }
  return covered;
}

// The cluster points near `h`'s placed model: in_spill within kSpillMarginM of its box, in_box
// within kBoxMarginM, and of those `explained` (with sq_dist) within the fitness distance
// (sqrt(fd2)) of its surface.
void CollectBoxPoints(const Points& cluster, float fd2, Hypothesis* h) {
  const ModelData& m = *h->model;
  size_t nearest = 0;
  float nearest_sq = 0.0f;
  h->explained.clear();
  h->sq_dist.clear();
  h->in_box.clear();
  h->in_spill.clear();
  const Eigen::Vector3f box_m = Eigen::Vector3f::Constant(kBoxMarginM);
  const Eigen::Vector3f spill_m = Eigen::Vector3f::Constant(kSpillMarginM);
  for (size_t i = 0; i < cluster.size(); ++i) {
    const Eigen::Vector3f q = h->pose.Inverse(cluster[i]);
    if ((q.array() < (m.lo - spill_m).array()).any() ||
        (q.array() > (m.hi + spill_m).array()).any()) {
      continue;
    }
    h->in_spill.push_back(static_cast<int>(i));
    if ((q.array() < (m.lo - box_m).array()).any() || (q.array() > (m.hi + box_m).array()).any()) {
      continue;
    }
    h->in_box.push_back(static_cast<int>(i));
    if (m.index.Nearest(q, fd2, &nearest, &nearest_sq)) {
      h->explained.push_back(static_cast<int>(i));
      h->sq_dist.push_back(nearest_sq);
    }
  }
}

}  // namespace

VfhSignature ComputeVfh(const Points& points, const Points& normals,
                        const Eigen::Vector3f& viewpoint) {
  VfhSignature out{};
  if (points.size() < 3) return out;
  Cloud::Ptr cloud = ToPcl(points);
  pcl::PointCloud<pcl::Normal>::Ptr n(new pcl::PointCloud<pcl::Normal>);
  n->resize(normals.size());
  for (size_t i = 0; i < normals.size(); ++i) (*n)[i].getNormalVector3fMap() = normals[i];
  pcl::VFHEstimation<pcl::PointXYZ, pcl::Normal, pcl::VFHSignature308> vfh;
  vfh.setInputCloud(cloud);
  vfh.setInputNormals(n);
  pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
  vfh.setSearchMethod(tree);
  vfh.setViewPoint(viewpoint.x(), viewpoint.y(), viewpoint.z());
  pcl::PointCloud<pcl::VFHSignature308> result;
  vfh.compute(result);
  if (result.empty()) return out;
  double sum = 0;
  for (int i = 0; i < kVfhBins; ++i) sum += result[0].histogram[i];
  for (int i = 0; i < kVfhBins; ++i) {
    out[i] = sum > 0 ? static_cast<float>(result[0].histogram[i] / sum) : 0.0f;
  }
  return out;
}

struct Recogniser::Impl {
  HybridOptions options;
  std::vector<Wall> walls;
  std::unordered_set<int64_t> occupied;  // map voxels (kOcclusionCellM) that block a beam

  bool LineOfSight(const Eigen::Vector3f& from, const Eigen::Vector3f& to) const;
  std::vector<std::unique_ptr<ModelData>> models;
  double largest_radius = 0;

  std::vector<Hypothesis> Search(const ModelData& m, int places, double hit_fraction,
                                 const Occupancy& occ, const Eigen::Vector3f& lo,
                                 const Eigen::Vector3f& hi, double floor_z) const;
  // `index`: over `cluster`.
  void Refine(const Points& cluster, const PointIndex& index, Hypothesis* h) const;
  void Score(const Points& cluster, const PointIndex& index, Hypothesis* h) const;

  // Steps of Search.
  std::vector<Placement> Placements(const ModelData& m, double hit_fraction, const Occupancy& occ,
                                    const Eigen::Vector3f& lo, const Eigen::Vector3f& hi,
                                    double floor_z) const;
  // Steps of Score: `placed` are the model's fine samples at the hypothesis' pose, `at` its
  // position, `centre` the middle of its height there.
  double WallPenetration(const ModelData& m, const Points& placed, const Eigen::Vector3f& at) const;
  Visibility SeenFrom(const ModelData& m, const Points& placed, const Planar& pose,
                      const Eigen::Vector3f& at, const Eigen::Vector3f& centre) const;
  double OccludedMissing(const Points& placed, const Visibility& seen,
                         const std::vector<char>& covered_at) const;
  // Steps of Recognise.
  std::vector<Candidate> RankModels(const VfhSignature& sig, const Eigen::Vector3f& lo,
                                    const Eigen::Vector3f& hi, double floor_z,
                                    std::vector<const ModelData*>* box_match,
                                    RecognitionTrace* trace) const;
  std::vector<Candidate> Candidates(const Points& cluster, const Points& normals,
                                    const Eigen::Vector3f& lo, const Eigen::Vector3f& hi,
                                    double floor_z, RecognitionTrace* trace) const;
  void Consider(Hypothesis h, const SearchTarget& fit, double dist, ClusterWork* w) const;
  void SearchIn(const ModelData& m, double dist, double hit_fraction, const SearchTarget& fit,
                ClusterWork* w) const;
  void SearchResidual(int forced, const std::vector<const ModelData*>& tied_models,
                      const std::vector<Candidate>& candidates, ClusterWork* w,
                      Selection* selection) const;
  void ResolveNearTies(const std::vector<int>& tied, const std::vector<Candidate>& candidates,
                       ClusterWork* w, Selection* selection) const;
};

Recogniser::Recogniser(const RecognitionLibrary& library, const HybridOptions& options,
                       const std::vector<core::StructurePlane>& structure, const Points& map_points)
    : impl_(new Impl) {
  impl_->options = options;
  const float inv = static_cast<float>(1.0 / kOcclusionCellM);
  impl_->occupied.reserve(map_points.size() / 2);
  for (const Eigen::Vector3f& p : map_points) impl_->occupied.insert(VoxelKeyOf(p, inv));
  for (const core::StructurePlane& p : structure) {
    if (p.kind != core::PlaneKind::kWall || p.outline.empty()) continue;
    impl_->walls.push_back(WallOf(p));
  }
  for (const RecognitionModel& rm : library.models()) {
    if (rm.surface_points.empty()) continue;
    std::unique_ptr<ModelData> m = MakeModelData(rm);
    impl_->largest_radius = std::max<double>(impl_->largest_radius, m->radius_xy);
    impl_->models.push_back(std::move(m));
  }
}

Recogniser::~Recogniser() { delete impl_; }

// Whether the beam from `from` (a model sample) to the viewpoint `to` passes no occupied map
// voxel, beyond twice the fitness distance from the sample (the object's own points).
bool Recogniser::Impl::LineOfSight(const Eigen::Vector3f& from, const Eigen::Vector3f& to) const {
  const Eigen::Vector3f ray = to - from;
  const float length = ray.norm();
  const Eigen::Vector3f dir = ray / std::max(length, 1e-6f);
  const float inv = static_cast<float>(1.0 / kOcclusionCellM);
  const float step = static_cast<float>(0.75 * kOcclusionCellM);
  int64_t last = std::numeric_limits<int64_t>::min();
  for (float t = static_cast<float>(2 * options.fitness_distance_m); t < length - 0.3f; t += step) {
    const int64_t key = VoxelKeyOf(from + t * dir, inv);
    if (key == last) continue;
    last = key;
    if (occupied.count(key)) return false;
  }
  return true;
}

// The placements of `m` (yaw_steps yaws, positions kPositionStepM apart over [lo, hi], on the
// floor) whose coarse samples hit the occupancy `occ` at least hit_fraction ×
// min_model_coverage × their number of times, most hits first (then x, y, yaw).
std::vector<Placement> Recogniser::Impl::Placements(const ModelData& m, double hit_fraction,
                                                    const Occupancy& occ, const Eigen::Vector3f& lo,
                                                    const Eigen::Vector3f& hi,
                                                    double floor_z) const {
  std::vector<Placement> cands;
  const int n = static_cast<int>(m.coarse.size());
  // Placements hitting the cluster's occupancy with at least this many coarse samples.
  const int min_hits = static_cast<int>(std::ceil(hit_fraction * options.min_model_coverage * n));
  const int nx = static_cast<int>((hi.x() - lo.x()) / kPositionStepM) + 1;
  const int ny = static_cast<int>((hi.y() - lo.y()) / kPositionStepM) + 1;
  std::vector<Eigen::Vector3f> rotated(n);
  for (int k = 0; k < options.yaw_steps; ++k) {
    const double yaw = 2 * M_PI * k / options.yaw_steps;
    Planar at{0, 0, floor_z, yaw};
    for (int i = 0; i < n; ++i) rotated[i] = at.Apply(m.coarse[i]);
    for (int ix = 0; ix < nx; ++ix) {
      for (int iy = 0; iy < ny; ++iy) {
        const Eigen::Vector3f t(lo.x() + ix * kPositionStepM, lo.y() + iy * kPositionStepM, 0);
        int hits = 0;
        for (int i = 0; i < n; ++i) hits += occ.At(occ.CellOf(rotated[i] + t)) ? 1 : 0;
        if (hits >= min_hits) cands.push_back({hits, t.x(), t.y(), yaw});
      }
    }
  }
  std::sort(cands.begin(), cands.end(), [](const Placement& a, const Placement& b) {
    if (a.hits != b.hits) return a.hits > b.hits;
    if (a.x != b.x) return a.x < b.x;
    if (a.y != b.y) return a.y < b.y;
    return a.yaw < b.yaw;
  });
  return cands;
}

std::vector<Hypothesis> Recogniser::Impl::Search(const ModelData& m, int places,
                                                 double hit_fraction, const Occupancy& occ,
                                                 const Eigen::Vector3f& lo,
                                                 const Eigen::Vector3f& hi, double floor_z) const {
  return DistinctPoses(m, places, Placements(m, hit_fraction, occ, lo, hi, floor_z), floor_z);
}

// Point-to-point ICP in the plane (x, y, yaw) of the model's fine samples to the cluster, with a
// shrinking pairing distance.
void Recogniser::Impl::Refine(const Points& cluster, const PointIndex& index, Hypothesis* h) const {
  size_t nearest = 0;
  float nearest_sq = 0.0f;
  for (int it = 0; it < options.icp_max_iterations; ++it) {
    const double frac = static_cast<double>(it) / std::max(1, options.icp_max_iterations - 1);
    // Coarse samples while the pairing distance is large, the fine ones at the end.
    const Points& src = frac < 0.7 ? h->model->coarse : h->model->fine;
    const double max_d = 0.2 + (options.fitness_distance_m - 0.2) * std::min(1.0, 1.5 * frac);
    Eigen::Vector2d ms = Eigen::Vector2d::Zero(), mt = Eigen::Vector2d::Zero();
    std::vector<std::pair<Eigen::Vector2d, Eigen::Vector2d>> pairs;
    for (const Eigen::Vector3f& s : src) {
      const Eigen::Vector3f p = h->pose.Apply(s);
      if (!index.Nearest(p, static_cast<float>(max_d * max_d), &nearest, &nearest_sq)) continue;
      pairs.emplace_back(p.head<2>().cast<double>(), cluster[nearest].head<2>().cast<double>());
      ms += pairs.back().first;
      mt += pairs.back().second;
    }
    if (pairs.size() < 5) return;
    ms /= pairs.size();
    mt /= pairs.size();
    double sxx = 0, sxy = 0;
    for (const auto& [a, b] : pairs) {
      const Eigen::Vector2d u = a - ms, v = b - mt;
      sxx += u.x() * v.x() + u.y() * v.y();
      sxy += u.x() * v.y() - u.y() * v.x();
    }
    const double dyaw = std::atan2(sxy, sxx);
    const double c = std::cos(dyaw), s = std::sin(dyaw);
    // New pose: rotate about the source mean by dyaw, move the mean onto the target mean.
    const Eigen::Vector2d t0(h->pose.x, h->pose.y);
    const Eigen::Vector2d rel = t0 - ms;
    const Eigen::Vector2d t1 =
        mt + Eigen::Vector2d(c * rel.x() - s * rel.y(), s * rel.x() + c * rel.y());
    h->pose.x = t1.x();
    h->pose.y = t1.y();
    h->pose.yaw = core::WrapAngle(h->pose.yaw + dyaw);
    if (std::abs(dyaw) < 1e-4 && (t1 - t0).norm() < 1e-4 && frac >= 0.7) break;
  }
}

// How far the placed model reaches past a wall plane (inside its outline) that its position
// `at` stands in front of (within its footprint radius plus the fitness distance); 0 when not.
double Recogniser::Impl::WallPenetration(const ModelData& m, const Points& placed,
                                         const Eigen::Vector3f& at) const {
  double penetration = 0;
  for (const Wall& w : walls) {
    const float side = w.n.dot(at) + w.d;
    if (std::abs(side) > m.radius_xy + options.fitness_distance_m) continue;
    const float away = side >= 0 ? -1.0f : 1.0f;  // towards the wall's other side
    for (const Eigen::Vector3f& p : placed) {
      const float past = away * (w.n.dot(p) + w.d);
      if (past <= penetration) continue;
      const float u = w.u.dot(p);
      if (u < w.u_lo || u > w.u_hi || p.z() < w.z_lo || p.z() > w.z_hi) continue;
      penetration = past;
    }
  }
  return penetration;
}

// Which samples of the placed model the viewpoints see (self-occlusion z-buffer; a viewpoint
// farther than viewpoint_range_m or behind a wall sees none) and the chance of a return near
// each; every sample is visible with chance 1 when there are no viewpoints.
Visibility Recogniser::Impl::SeenFrom(const ModelData& m, const Points& placed, const Planar& pose,
                                      const Eigen::Vector3f& at,
                                      const Eigen::Vector3f& centre) const {
  Visibility seen;
  seen.visible.assign(placed.size(), options.viewpoints.empty() ? 1 : 0);
  // The chance that a visible sample has a return within the fitness distance: the disc of that
  // radius over the area one beam covers on its surface ((r·step)² / cos incidence), at most 1.
  const float disc =
      static_cast<float>(M_PI * options.fitness_distance_m * options.fitness_distance_m);
  const float step = static_cast<float>(options.sensor_angular_step_rad);
  const float c = std::cos(static_cast<float>(pose.yaw)),
              s = std::sin(static_cast<float>(pose.yaw));
  seen.chance.assign(placed.size(), options.viewpoints.empty() ? 1.0f : 0.0f);
  for (const Eigen::Vector3f& vp : options.viewpoints) {
    if ((vp - at).head<2>().norm() > options.viewpoint_range_m) continue;
    bool blocked = false;
    for (const Wall& w : walls) blocked = blocked || w.Blocks(vp, centre);
    if (blocked) continue;
    const double pixel =
        kPixelSampleLeaves * kFineSampleLeafM / std::max(kMinViewDistanceM, (vp - at).norm());
    seen.seen_from.emplace_back(&vp, std::vector<std::pair<int, float>>());
    for (int i : VisibleIndices(placed, vp, pixel)) {
      const Eigen::Vector3f& nm = m.fine_normals[i];
      const Eigen::Vector3f n(c * nm.x() - s * nm.y(), s * nm.x() + c * nm.y(), nm.z());
      const Eigen::Vector3f ray = vp - placed[i];
      const float r = ray.norm();
      const float cosine = std::abs(n.dot(ray)) / std::max(r, 1e-3f);
      const float p = std::min(1.0f, disc * cosine / std::max(1e-8f, (r * step) * (r * step)));
      if (p < kMinReturnChance) continue;
      seen.visible[i] = 1;
      seen.chance[i] = std::max(seen.chance[i], p);
      seen.seen_from.back().second.emplace_back(i, p);
    }
  }
  return seen;
}

// The returns the uncovered samples should have had, counting a sample's chance only from the
// viewpoints with a free line of sight to it: samples behind other map content (a chair under a
// table, a shelf beside a bookcase, a locker beside another) were not seen either way.
double Recogniser::Impl::OccludedMissing(const Points& placed, const Visibility& seen,
                                         const std::vector<char>& covered_at) const {
  std::vector<float> expected(placed.size(), 0.0f);
  for (const auto& [vp, indices] : seen.seen_from) {
    for (const auto& [i, p] : indices) {
      if (covered_at[i] || expected[i] >= p) continue;
      if (LineOfSight(placed[i], *vp)) expected[i] = p;
    }
  }
  double missing = 0;
  for (float e : expected) missing += e;
  return missing;
}

void Recogniser::Impl::Score(const Points& cluster, const PointIndex& index, Hypothesis* h) const {
  const ModelData& m = *h->model;
  const float fd2 = static_cast<float>(options.fitness_distance_m * options.fitness_distance_m);
  Points placed(m.fine.size());
  for (size_t i = 0; i < m.fine.size(); ++i) placed[i] = h->pose.Apply(m.fine[i]);
  const Eigen::Vector3f at(static_cast<float>(h->pose.x), static_cast<float>(h->pose.y),
                           static_cast<float>(h->pose.z));
  const Eigen::Vector3f centre = at + Eigen::Vector3f(0, 0, 0.5f * (m.hi.z() + m.lo.z()));
  h->wall_penetration = WallPenetration(m, placed, at);
  const Visibility seen = SeenFrom(m, placed, h->pose, at, centre);
  // Coverage: the covered samples over those plus the returns the uncovered ones should have had.
  std::vector<char> covered_at(placed.size(), 0);
  double missing = 0;
  const int covered = CountCovered(placed, seen, index, fd2, &covered_at, &missing);
  h->coverage = covered + missing > 0 ? covered / (covered + missing) : 0.0;
  CollectBoxPoints(cluster, fd2, h);
  // A sample without map points only speaks against the model when some viewpoint had a free
  // line of sight to it (OccludedMissing).
  // (Skipped for hypotheses that cannot be accepted: they explain under a fifth of the points
  // in their box; the ray marching is the costly part of the coverage.)
  if (!occupied.empty() && covered > 0 && missing > 0 &&
      h->explained.size() >= kLeastPrecisionForOcclusion * h->in_box.size()) {
    missing = OccludedMissing(placed, seen, covered_at);
    h->coverage = covered / (covered + missing);
  }
}

// The library models that fit a cluster of box [lo, hi] standing on `floor_z`, nearest view
// signature to `sig` first (then by id); `box_match` gets those whose box matches the
// cluster's. Every model goes to the trace.
std::vector<Candidate> Recogniser::Impl::RankModels(const VfhSignature& sig,
                                                    const Eigen::Vector3f& lo,
                                                    const Eigen::Vector3f& hi, double floor_z,
                                                    std::vector<const ModelData*>* box_match,
                                                    RecognitionTrace* trace) const {
  const Eigen::Vector3f extent = hi - lo;
  std::vector<Candidate> ranked;
  for (const auto& m : models) {
    double best = std::numeric_limits<double>::infinity();
    for (const VfhSignature& s : m->model->signatures)
      best = std::min(best, SignatureDistance(sig, s));
    const Eigen::Vector3f size = m->hi - m->lo;
    // Size gate: the model must fit in the cluster (allowing for what the floor trimmed).
    const float slack = static_cast<float>(options.max_size_mismatch_m);
    // Heights from the floor the models stand on: an occluded lower part (chair legs behind a
    // table) does not make the object shorter.
    const float height = hi.z() - static_cast<float>(floor_z);
    const bool fits = size.z() <= height + slack &&
                      size.head<2>().maxCoeff() <= extent.head<2>().norm() + slack &&
                      size.z() >= kMinModelHeightFraction * extent.z();
    if (fits) ranked.emplace_back(best, m.get());
    // A second retrieval cue beside the view signatures: the model's box matches the cluster's
    // (height from the floor, footprint diagonal), so a cluster seen from all around, unlike
    // any single library view, still gets its model.
    if (fits && std::abs(size.z() - height) <= slack &&
        std::abs(size.head<2>().norm() - extent.head<2>().norm()) <= 2 * slack) {
      box_match->push_back(m.get());
    }
    if (trace) trace->candidates.push_back({m->model->id, best, fits, false});
  }
  std::sort(ranked.begin(), ranked.end(), [](const auto& a, const auto& b) {
    return a.first != b.first ? a.first < b.first : a.second->model->id < b.second->model->id;
  });
  return ranked;
}

// The models to search in a cluster of box [lo, hi]: VFH of the whole cluster; the nearest
// library views give the candidates' order and, when the cluster has the size of one object,
// the candidates (the vfh_neighbours nearest within vfh_max_distance, and the box matches).
std::vector<Candidate> Recogniser::Impl::Candidates(const Points& cluster, const Points& normals,
                                                    const Eigen::Vector3f& lo,
                                                    const Eigen::Vector3f& hi, double floor_z,
                                                    RecognitionTrace* trace) const {
  const Eigen::Vector3f extent = hi - lo;
  const VfhSignature sig = ClusterSignature(cluster, normals, lo, hi);
  std::vector<const ModelData*> box_match;
  const std::vector<Candidate> ranked = RankModels(sig, lo, hi, floor_z, &box_match, trace);
  const double single_radius = 0.5 * extent.head<2>().norm();
  std::vector<Candidate> candidates;
  for (size_t k = 0; k < ranked.size(); ++k) {
    const bool single = single_radius <= ranked[k].second->radius_xy + kSingleObjectSlackM;
    const bool by_box =
        std::find(box_match.begin(), box_match.end(), ranked[k].second) != box_match.end();
    if (single && !by_box &&
        (static_cast<int>(k) >= options.vfh_neighbours ||
         ranked[k].first > options.vfh_max_distance)) {
      continue;
    }
    candidates.push_back(ranked[k]);
  }
  if (trace) {
    std::sort(trace->candidates.begin(), trace->candidates.end(),
              [](const auto& a, const auto& b) { return a.vfh_distance < b.vfh_distance; });
    for (RecognitionTrace::Candidate& t : trace->candidates) {
      for (const auto& c : candidates) t.searched = t.searched || c.second->model->id == t.model_id;
    }
  }
  return candidates;
}

// A hypothesis refined against `fit` (the cluster, or what the selected objects leave of it)
// and scored against the whole cluster; kept when it passes the coverage gate.
void Recogniser::Impl::Consider(Hypothesis h, const SearchTarget& fit, double dist,
                                ClusterWork* w) const {
  Refine(fit.points, fit.index, &h);
  Score(w->whole.points, w->whole.index, &h);
  h.vfh_distance = dist;
  const bool passes = h.coverage >= options.min_model_coverage;
  if (w->trace)
    h.trace_slot = RecordHypothesis(h, passes, w->whole.points.size(), options, w->trace);
  if (passes) w->hyps.push_back(std::move(h));
}

// Searches `m` (VFH distance `dist`) in `fit` and considers every pose found.
void Recogniser::Impl::SearchIn(const ModelData& m, double dist, double hit_fraction,
                                const SearchTarget& fit, ClusterWork* w) const {
  for (Hypothesis& h : Search(m, PlacesFor(m, fit.hi - fit.lo), hit_fraction, fit.occupancy, fit.lo,
                              fit.hi, w->floor_z)) {
    Consider(std::move(h), fit, dist, w);
  }
}

// The selection with `forced` taken first, and `tied_models` searched again in what it leaves of
// the cluster (when that is enough for an object).
void Recogniser::Impl::SearchResidual(int forced, const std::vector<const ModelData*>& tied_models,
                                      const std::vector<Candidate>& candidates, ClusterWork* w,
                                      Selection* selection) const {
  selection->Select(forced);
  const Points& cluster = w->whole.points;
  Points left;
  for (size_t i = 0; i < cluster.size(); ++i) {
    if (selection->owner()[i] < 0) left.push_back(cluster[i]);
  }
  if (static_cast<int>(left.size()) < MinNewPoints(options)) return;
  const SearchTarget residual(left);
  for (const ModelData* m : tied_models) {
    double dist = 0;
    for (const auto& [d, cm] : candidates) dist = cm == m ? d : dist;
    SearchIn(*m, dist, kResidualHits, residual, w);
  }
}

// Near ties between two models at one place (a cupboard 9 cm wider than a bookcase explains
// more of a row of two bookcases): each is taken first, the models are searched again in what
// the selection leaves of the cluster, and the selection with the best total score wins.
void Recogniser::Impl::ResolveNearTies(const std::vector<int>& tied,
                                       const std::vector<Candidate>& candidates, ClusterWork* w,
                                       Selection* selection) const {
  std::vector<const ModelData*> tied_models;
  for (int k : tied) {
    if (std::find(tied_models.begin(), tied_models.end(), w->hyps[k].model) == tied_models.end()) {
      tied_models.push_back(w->hyps[k].model);
    }
  }
  for (int k : tied) SearchResidual(k, tied_models, candidates, w, selection);
  int best = -1;
  double best_total = selection->Select(-1);
  for (int k : tied) {
    const double total = selection->Select(k);
    if (total > best_total) {
      best_total = total;
      best = k;
    }
  }
  selection->Select(best);
}

std::vector<int> Recogniser::Recognise(const Points& cluster, const Points& normals,
                                       uint64_t cluster_id, double floor_z,
                                       std::vector<core::ObjectInstance>* objects,
                                       RecognitionTrace* trace) const {
  const HybridOptions& o = impl_->options;
  std::vector<int> rest(cluster.size());
  for (size_t i = 0; i < cluster.size(); ++i) rest[i] = static_cast<int>(i);
  if (impl_->models.empty() || cluster.size() < kMinRecognitionPoints) return rest;

  Eigen::Vector3f lo, hi;
  BoundsOf(cluster, &lo, &hi);
  if ((hi - lo).head<2>().norm() > o.max_recognition_extent_m) {
    if (trace) trace->note = "cluster wider than max_recognition_extent_m";
    return rest;
  }
  const std::vector<Candidate> candidates =
      impl_->Candidates(cluster, normals, lo, hi, floor_z, trace);
  if (candidates.empty()) {
    if (trace) trace->note = "no candidate model";
    return rest;
  }

  const SearchTarget whole(cluster);
  ClusterWork w{whole, floor_z, trace, {}};
  for (const auto& [dist, m] : candidates) impl_->SearchIn(*m, dist, kClusterHits, whole, &w);
  // Greedy selection by explained points, then a joint strict check; rejected ones are banned
  // and the selection redone.
  Selection selection(w.hyps, cluster.size(), o);
  selection.Select(-1);
  const std::vector<int> tied = selection.NearTies();
  if (!tied.empty()) impl_->ResolveNearTies(tied, candidates, &w, &selection);

  for (int k : selection.Survivors()) {
    const Hypothesis& h = w.hyps[k];
    if (trace) trace->hypotheses[h.trace_slot].accepted = true;
    objects->push_back(MakeObject(h, CountFor(h, k, selection.owner()), cluster_id));
  }
  rest.clear();
  for (size_t i = 0; i < cluster.size(); ++i) {
    if (!selection.Explains(i)) rest.push_back(static_cast<int>(i));
  }
  return rest;
}

}  // namespace hybridmap::mapping::internal
