// The gRPC floor for query_bench: a server that answers Query.GetTiles with the very messages
// hybridmapd would send, serialised once at start-up, and does nothing else per call — no version
// lookup, no checks, no cache, no lane, no SQLite. What the load generator measures against it is
// gRPC's own cost (HTTP/2 framing, flow control, the kernel's loopback copy, the client's parse) on
// this machine: the rate no query server built on gRPC can exceed here.
//
//   query_bench --ab-bin build/bench/grpc_floor_server --no-ingest
//
// runs every query phase against hybridmapd (A) and this floor (B), interleaved repeat by repeat,
// on the same tiles. It takes hybridmapd's start-up flags (`--listen`, `--db`, `--port-file`;
// others are ignored), reads the latest version of every points tile of every map in `--db` once,
// and serves those. ListTiles answers with an empty list (the load generator only uses it to
// connect); every other RPC is UNIMPLEMENTED. Keys it does not hold are skipped, not an error:
// this is a benchmark fixture, not a query server.
#include <grpcpp/grpcpp.h>
#include <grpcpp/support/byte_buffer.h>
#include <grpcpp/support/slice.h>
#include <pthread.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "engine/ingest_limits.h"
#include "hybridmap/v1/query.grpc.pb.h"
#include "proto/wire.h"
#include "service/tile_encoding.h"
#include "storage/sqlite/sqlite_map_store.h"

namespace hybridmap {
namespace {

// Every part of a tile as the wire bytes of its TilePart (refcounted slices, shared by every
// answer that sends them).
using Parts = std::vector<grpc::Slice>;

class FloorQuery final : public v1::Query::WithRawCallbackMethod_GetTiles<v1::Query::Service> {
 public:
  explicit FloorQuery(std::map<core::TileKey, Parts> tiles) : tiles_(std::move(tiles)) {}

  grpc::Status ListTiles(grpc::ServerContext* /*context*/, const v1::ListTilesRequest* /*request*/,
                         v1::ListTilesResponse* /*response*/) override {
    return grpc::Status::OK;
  }

  grpc::ServerWriteReactor<grpc::ByteBuffer>* GetTiles(grpc::CallbackServerContext* /*context*/,
                                                       const grpc::ByteBuffer* raw) override {
    auto* writer = new Writer;
    v1::GetTilesRequest request;
    grpc::ByteBuffer copy(*raw);  // shares the slices
    if (!grpc::SerializationTraits<v1::GetTilesRequest>::Deserialize(&copy, &request).ok()) {
      writer->Finish(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                                  "GetTiles: the request is not a GetTilesRequest"));
      return writer;
    }
    for (const v1::TileKey& proto : request.keys()) {
      const absl::StatusOr<core::TileKey> key = wire::FromProto(proto, "keys");
      if (!key.ok()) continue;
      const auto it = tiles_.find(*key);
      if (it == tiles_.end()) continue;
      for (const grpc::Slice& part : it->second) writer->parts.push_back(&part);
    }
    writer->Next();
    return writer;
  }

 private:
  class Writer final : public grpc::ServerWriteReactor<grpc::ByteBuffer> {
   public:
    void Next() {
      if (next_ == parts.size()) {
        Finish(grpc::Status::OK);
        return;
      }
      buffer_ = grpc::ByteBuffer(parts[next_++], 1);
      if (next_ == parts.size()) {  // the status goes out with the last message, as hybridmapd's
        StartWriteAndFinish(&buffer_, grpc::WriteOptions(), grpc::Status::OK);
      } else {
        StartWrite(&buffer_);
      }
    }
    void OnWriteDone(bool ok) override {
      if (next_ == parts.size()) return;  // finished with the last write
      if (!ok) {
        Finish(grpc::Status(grpc::StatusCode::CANCELLED, "the client went away"));
        return;
      }
      Next();
    }
    void OnDone() override { delete this; }

    std::vector<const grpc::Slice*> parts;

   private:
    size_t next_ = 0;
    grpc::ByteBuffer buffer_;
  };

  const std::map<core::TileKey, Parts> tiles_;
};

absl::StatusOr<std::map<core::TileKey, Parts>> LoadTiles(const std::string& db) {
  storage::SqliteOptions so;
  so.path = db;
  so.read_only = true;
  absl::StatusOr<std::unique_ptr<storage::MapStore>> store = storage::SqliteMapStore::Open(so);
  if (!store.ok()) return store.status();
  absl::StatusOr<std::vector<storage::MapRecord>> maps = (*store)->ListMaps();
  if (!maps.ok()) return maps.status();
  std::map<core::TileKey, Parts> tiles;
  for (const storage::MapRecord& map : *maps) {
    absl::StatusOr<storage::VersionRange> range = (*store)->GetVersionRange(map.name);
    if (!range.ok()) return range.status();
    const core::Version* latest = &range->latest;
    absl::StatusOr<std::vector<storage::TileInfo>> infos =
        (*store)->ListTiles(map.name, core::Layer::kPoints, 0, *latest);
    if (!infos.ok()) return infos.status();
    for (const storage::TileInfo& info : *infos) {
      absl::StatusOr<storage::TileData> tile = (*store)->GetTile(map.name, info.key, *latest);
      if (!tile.ok()) return tile.status();
      Parts& parts = tiles[info.key];
      for (uint32_t i = 0; i < tile->parts.size(); ++i) {
        v1::TilePart message;
        service::PartToProto(*tile, i, *latest, &message);
        parts.emplace_back(message.SerializeAsString());
      }
    }
  }
  return tiles;
}

int Main(int argc, char** argv) {
  // SIGTERM / SIGINT are taken synchronously below (query_bench stops its daemons with SIGTERM
  // and expects exit status 0); blocked here, before any thread exists, so every thread inherits
  // the mask.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGTERM);
  sigaddset(&stop_signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);

  CLI::App app{"gRPC floor for query_bench: serves prebuilt GetTiles answers"};
  std::string listen = "127.0.0.1:0";
  std::string db;
  std::string port_file;
  app.add_option("--listen", listen, "address to listen on");
  app.add_option("--db", db, "SQLite map store whose latest points tiles are served")->required();
  app.add_option("--port-file", port_file, "write the bound port here");
  app.allow_extras();  // hybridmapd's other flags (--log-level, --hybrid-pass, ...)
  CLI11_PARSE(app, argc, argv);

  absl::StatusOr<std::map<core::TileKey, Parts>> tiles = LoadTiles(db);
  if (!tiles.ok()) {
    std::cerr << "grpc_floor_server: " << tiles.status() << "\n";
    return 1;
  }
  FloorQuery query(*std::move(tiles));
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort(listen, grpc::InsecureServerCredentials(), &port);
  builder.SetMaxReceiveMessageSize(static_cast<int>(engine::kMaxMessageBytes));
  builder.SetMaxSendMessageSize(static_cast<int>(engine::kMaxMessageBytes));
  builder.RegisterService(&query);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (!server || port == 0) {
    std::cerr << "grpc_floor_server: cannot listen on " << listen << "\n";
    return 1;
  }
  if (!port_file.empty()) {
    const std::string tmp = port_file + ".tmp";
    std::ofstream(tmp) << port << "\n";
    std::rename(tmp.c_str(), port_file.c_str());
  }
  int signal = 0;
  sigwait(&stop_signals, &signal);
  // Calls still in flight are cancelled after a grace period, so that the process always exits.
  server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
  return 0;
}

}  // namespace
}  // namespace hybridmap

int main(int argc, char** argv) { return hybridmap::Main(argc, argv); }
