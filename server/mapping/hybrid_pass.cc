// The hybrid pass. (Step 0: the API only; the implementation follows in the next commits.)
#include "server/mapping/hybrid_pass.h"

namespace hybridmap::mapping {

absl::StatusOr<std::vector<VfhSignature>> ComputeViewSignatures(const ModelMesh&,
                                                                const SignatureOptions&) {
  return absl::UnimplementedError("ComputeViewSignatures: not implemented yet");
}
absl::Status WriteSignatureFile(const std::string&, const std::vector<VfhSignature>&) {
  return absl::UnimplementedError("WriteSignatureFile: not implemented yet");
}
absl::StatusOr<std::vector<VfhSignature>> ReadSignatureFile(const std::string&) {
  return absl::UnimplementedError("ReadSignatureFile: not implemented yet");
}
absl::StatusOr<RecognitionLibrary> RecognitionLibrary::Load(const std::string&) {
  return absl::UnimplementedError("RecognitionLibrary::Load: not implemented yet");
}
absl::Status RecognitionLibrary::AddModelFromMeshFile(const std::string&, const std::string&,
                                                      const std::string&) {
  return absl::UnimplementedError("AddModelFromMeshFile: not implemented yet");
}
absl::Status RecognitionLibrary::AddModel(const std::string&, const std::string&,
                                          const ModelMesh&, const std::string&) {
  return absl::UnimplementedError("AddModel: not implemented yet");
}
const RecognitionModel* RecognitionLibrary::Find(const std::string& id) const {
  for (const RecognitionModel& m : models_) {
    if (m.id == id) return &m;
  }
  return nullptr;
}
absl::StatusOr<core::HybridMap> BuildHybridMap(const core::PointCloud&, const RecognitionLibrary&,
                                               const HybridOptions&, HybridStats*,
                                               const core::HybridMap*) {
  return absl::UnimplementedError("BuildHybridMap: not implemented yet");
}
absl::StatusOr<core::HybridMap> UpdateHybridMap(const core::PointCloud&,
                                                const Eigen::AlignedBox3f&,
                                                const core::HybridMap&,
                                                const RecognitionLibrary&, const HybridOptions&,
                                                HybridStats*) {
  return absl::UnimplementedError("UpdateHybridMap: not implemented yet");
}

}  // namespace hybridmap::mapping
