// Writes the generated seed corpora of the fuzz targets: valid inputs made by the product's own
// encoders and writers, a few KB each. `fuzz_seeds <dir>` writes <dir>/<target>/<name>; the
// seeds taken from the repository (scenes, configs) and the regression inputs are not written here.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "core/draco_codec.h"
#include "core/file_io.h"
#include "core/hybrid_codec.h"
#include "core/testing/hybrid_fixture.h"
#include "hybridmap/v1/ingest.pb.h"
#include "io/scan_io.h"
#include "proto/wire.h"
#include "sim/mesh.h"

namespace hybridmap::fuzz {
namespace {

namespace fs = std::filesystem;

void WriteSeed(const fs::path& dir, const std::string& name, const std::string& bytes) {
  fs::create_directories(dir);
  std::ofstream(dir / name, std::ios::binary | std::ios::trunc) << bytes;
}

// A small scan: a 10 × 10 grid on a tilted plane, intensity rising along it when asked.
core::PointCloud SmallCloud(bool with_intensity) {
  core::PointCloud cloud;
  for (int i = 0; i < 10; ++i) {
    for (int j = 0; j < 10; ++j) {
      cloud.points.emplace_back(0.1f * static_cast<float>(i), 0.1f * static_cast<float>(j),
                                0.05f * static_cast<float>(i + j));
      if (with_intensity) cloud.intensity.push_back(static_cast<float>(i * 10 + j));
    }
  }
  return cloud;
}

core::EncodedCloud Encode(bool with_intensity, bool preserve_order) {
  core::DracoEncodeOptions options;
  options.preserve_order = preserve_order;
  auto encoded = core::EncodeDraco(SmallCloud(with_intensity), options);
  if (!encoded.ok()) {
    std::fprintf(stderr, "fuzz_seeds: %s\n", std::string(encoded.status().message()).c_str());
    std::exit(1);
  }
  return *encoded;
}

void WriteDracoSeeds(const fs::path& corpus) {
  WriteSeed(corpus / "fuzz_draco_scan", "kdtree.drc", Encode(false, false).bytes);
  WriteSeed(corpus / "fuzz_draco_scan", "kdtree_intensity.drc", Encode(true, false).bytes);
  WriteSeed(corpus / "fuzz_draco_scan", "sequential.drc", Encode(false, true).bytes);
  WriteSeed(corpus / "fuzz_draco_scan", "sequential_intensity.drc", Encode(true, true).bytes);
}

// One scan of `seq` as `chunks` ScanUpload messages, each framed as the upload fuzzer reads it
// (2-byte little-endian length, then the serialised message).
std::string UploadStream(uint64_t seq, int chunks, bool with_intensity) {
  const core::EncodedCloud encoded = Encode(with_intensity, false);
  v1::ScanHeader header;
  header.set_map_id("lab");
  header.set_robot_id("r1");
  header.set_session_id("r1.run");
  header.set_seq(seq);
  header.set_stamp_ns(1'000'000'000LL * static_cast<int64_t>(seq));
  wire::ToProto(core::Pose::Identity(), header.mutable_odom_pose());
  header.set_sensor_kind(v1::SENSOR_KIND_TOF_CAMERA);
  v1::PointCloudEncoding* e = header.mutable_encoding();
  e->set_codec(encoded.codec);
  e->set_codec_version(encoded.codec_version);
  e->set_point_count(encoded.point_count);
  e->set_quantization_bits(static_cast<uint32_t>(encoded.quantization_bits));
  e->set_has_intensity(encoded.has_intensity);
  header.set_payload_bytes(encoded.bytes.size());
  header.set_payload_crc32(wire::PayloadCrc32(encoded.bytes));
  std::string stream;
  const size_t step = (encoded.bytes.size() + chunks - 1) / static_cast<size_t>(chunks);
  for (int i = 0; i < chunks; ++i) {
    v1::ScanUpload m;
    if (i == 0) *m.mutable_header() = header;
    m.set_chunk_index(static_cast<uint32_t>(i));
    m.set_chunk_count(static_cast<uint32_t>(chunks));
    m.set_data(encoded.bytes.substr(static_cast<size_t>(i) * step, step));
    const std::string bytes = m.SerializeAsString();
    stream.push_back(static_cast<char>(bytes.size() & 0xff));
    stream.push_back(static_cast<char>(bytes.size() >> 8));
    stream += bytes;
  }
  return stream;
}

void WriteUploadSeeds(const fs::path& corpus) {
  const fs::path dir = corpus / "fuzz_scan_upload";
  WriteSeed(dir, "one_chunk", UploadStream(1, 1, false));
  WriteSeed(dir, "three_chunks_intensity", UploadStream(7, 3, true));
  WriteSeed(dir, "two_scans", UploadStream(1, 1, false) + UploadStream(2, 2, true));
}

void WriteHybridSeeds(const fs::path& corpus) {
  const core::HybridMap map = core::testing::MakeTestHybridMap();
  core::HybridEncodeOptions options;
  const fs::path dir = corpus / "fuzz_hybrid_tile";
  // One plane, a few objects, one mesh, one cluster: each layer's payload stays a few KB.
  auto structure = core::EncodeStructurePayload({map.planes.back()}, options);
  auto objects = core::EncodeObjectsPayload(map.objects);
  auto meshes = core::EncodeMeshesPayload({map.meshes.front()}, options);
  auto clusters = core::EncodeClustersPayload({map.clusters.front()}, options);
  if (!structure.ok() || !objects.ok() || !meshes.ok() || !clusters.ok()) {
    std::fprintf(stderr, "fuzz_seeds: hybrid payloads failed to encode\n");
    std::exit(1);
  }
  WriteSeed(dir, "structure.hmhl", *structure);
  WriteSeed(dir, "objects.hmhl", *objects);
  WriteSeed(dir, "meshes.hmhl", *meshes);
  WriteSeed(dir, "clusters.hmhl", *clusters);
}

// Scan files as io::WriteScanFile writes them (binary), beside hand-written ASCII ones.
void WriteScanFileSeeds(const fs::path& corpus, const fs::path& scratch) {
  for (const char* ext : {".pcd", ".ply"}) {
    const fs::path dir = corpus / (std::string(ext) == ".pcd" ? "fuzz_pcd_scan" : "fuzz_ply_scan");
    for (bool with_intensity : {false, true}) {
      const fs::path file = scratch / (std::string("scan") + ext);
      if (!io::WriteScanFile(file.string(), SmallCloud(with_intensity)).ok()) std::exit(1);
      WriteSeed(dir, std::string(with_intensity ? "binary_intensity" : "binary") + ext,
                core::ReadFile(fs::path(file).string()).value_or(""));
    }
  }
  WriteSeed(corpus / "fuzz_pcd_scan", "ascii.pcd",
            "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\n"
            "COUNT 1 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n"
            "0 0 0 1\n1 0 0 2\nnan nan nan 0\n");
  WriteSeed(corpus / "fuzz_ply_scan", "ascii.ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            "property float z\nproperty float intensity\nend_header\n0 0 0 1\n1 0 0 2\n0 1 0 3\n");
}

// Meshes as sim::WritePlyMesh writes them (binary), and an ASCII one for the upload parser.
void WriteMeshSeeds(const fs::path& corpus, const fs::path& scratch) {
  sim::TriangleMesh box;
  box.AddBox(Eigen::Vector3f(0.0f, 0.0f, 0.0f), Eigen::Vector3f(0.5f, 0.4f, 0.8f));
  const fs::path file = scratch / "box.ply";
  if (!sim::WritePlyMesh(file.string(), box, {"fuzz seed"}).ok()) std::exit(1);
  WriteSeed(corpus / "fuzz_sim_mesh_ply", "box.ply",
            core::ReadFile(fs::path(file).string()).value_or(""));
  WriteSeed(corpus / "fuzz_model_ply", "box.ply",
            core::ReadFile(fs::path(file).string()).value_or(""));
  WriteSeed(corpus / "fuzz_model_ply", "ascii_quad.ply",
            "ply\nformat ascii 1.0\nelement vertex 4\nproperty double x\nproperty double y\n"
            "property double z\nproperty uchar red\nelement face 2\n"
            "property list uchar int vertex_indices\nend_header\n0 0 0 1\n1 0 0 2\n1 1 0 3\n"
            "0 1 0 4\n3 0 1 2\n3 0 2 3\n");
}

}  // namespace
}  // namespace hybridmap::fuzz

int main(int argc, char** argv) {
  namespace fs = std::filesystem;
  if (argc != 2) {
    std::fprintf(stderr, "usage: fuzz_seeds <corpus dir>\n");
    return 2;
  }
  const fs::path corpus = argv[1];
  const fs::path scratch = fs::temp_directory_path() / "hybridmap-fuzz-seeds";
  fs::create_directories(scratch);
  hybridmap::fuzz::WriteDracoSeeds(corpus);
  hybridmap::fuzz::WriteUploadSeeds(corpus);
  hybridmap::fuzz::WriteHybridSeeds(corpus);
  hybridmap::fuzz::WriteScanFileSeeds(corpus, scratch);
  hybridmap::fuzz::WriteMeshSeeds(corpus, scratch);
  fs::remove_all(scratch);
  return 0;
}
