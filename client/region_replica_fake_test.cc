// RegionReplica against an in-process fake of the Query service (QueryRegion and WatchMap over a
// scripted list of versions): tiles added, changed and dropped arrive as one update each, the
// snapshot is exactly the latest version, and a watch stream that breaks is resumed.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "client/region_replica.h"
#include "core/content_hash.h"
#include "hybridmap/v1/query.grpc.pb.h"
#include "proto/wire.h"

namespace hybridmap::client {
namespace {

using Contents = std::map<core::TileKey, std::string>;  // one part per tile

core::TileKey Key(int ix) {
  core::TileKey key;
  key.ix = ix;
  return key;
}

class FakeQuery final : public v1::Query::Service {
 public:
  FakeQuery() { versions_.push_back({}); }

  void Commit(Contents contents) {
    std::lock_guard<std::mutex> lock(mu_);
    versions_.push_back(std::move(contents));
    cv_.notify_all();
  }
  void BreakNextWatch() { break_watch_ = true; }
  int watches() const { return watches_.load(); }

  grpc::Status QueryRegion(grpc::ServerContext*, const v1::QueryRegionRequest* request,
                           grpc::ServerWriter<v1::RegionMessage>* writer) override {
    std::lock_guard<std::mutex> lock(mu_);
    const int64_t version = static_cast<int64_t>(versions_.size()) - 1;
    const Contents& tiles = versions_.back();
    std::map<core::TileKey, uint64_t> known;
    for (const v1::KnownTile& k : request->known()) {
      known[*wire::FromProto(k.key(), "known")] = k.content_hash();
    }
    v1::RegionMessage summary_message;
    v1::RegionSummary* summary = summary_message.mutable_summary();
    summary->set_map_id(request->map_id());
    summary->set_version(version);
    std::vector<core::TileKey> send;
    for (const auto& [key, data] : tiles) {
      auto it = known.find(key);
      if (it != known.end() && it->second == core::Fnv1a64(data)) {
        summary->set_unchanged(summary->unchanged() + 1);
      } else {
        send.push_back(key);
        wire::ToProto(key, summary->add_send()->mutable_key());
      }
    }
    for (const auto& [key, hash] : known) {
      if (tiles.count(key) == 0) wire::ToProto(key, summary->add_drop());
    }
    writer->Write(summary_message);
    for (const core::TileKey& key : send) {
      v1::RegionMessage message;
      v1::TilePart* part = message.mutable_part();
      wire::ToProto(key, part->mutable_key());
      part->set_version(version);
      part->set_written_in_version(version);
      part->set_content_hash(core::Fnv1a64(tiles.at(key)));
      part->set_part_index(0);
      part->set_part_count(1);
      part->mutable_encoding()->set_codec("fake");
      part->set_data(tiles.at(key));
      writer->Write(message);
    }
    return grpc::Status::OK;
  }

  grpc::Status WatchMap(grpc::ServerContext* context, const v1::WatchMapRequest* request,
                        grpc::ServerWriter<v1::MapEvent>* writer) override {
    ++watches_;
    int64_t sent = request->from_version();
    while (!context->IsCancelled()) {
      std::vector<v1::MapEvent> events;
      {
        std::unique_lock<std::mutex> lock(mu_);
        cv_.wait_for(lock, std::chrono::milliseconds(20));
        for (; sent + 1 < static_cast<int64_t>(versions_.size()); ++sent) {
          v1::MapEvent& event = events.emplace_back();
          event.set_map_id(request->map_id());
          event.set_version(sent + 1);
          event.set_created_ns(1);
          for (const core::TileKey& key : Changed(versions_[sent], versions_[sent + 1])) {
            wire::ToProto(key, event.add_changed());
          }
        }
      }
      // Written without the lock: an in-process Write waits for the client to read.
      for (const v1::MapEvent& event : events) {
        if (break_watch_.exchange(false)) return grpc::Status(grpc::UNAVAILABLE, "broken");
        writer->Write(event);
      }
    }
    return grpc::Status::OK;
  }

 private:
  static std::vector<core::TileKey> Changed(const Contents& a, const Contents& b) {
    std::vector<core::TileKey> keys;
    for (const auto& [key, data] : b) {
      if (a.count(key) == 0 || a.at(key) != data) keys.push_back(key);
    }
    for (const auto& [key, data] : a) {
      if (b.count(key) == 0) keys.push_back(key);
    }
    return keys;
  }

  std::mutex mu_;
  std::condition_variable cv_;
  std::vector<Contents> versions_;  // guarded by mu_; [0] the empty map
  std::atomic<bool> break_watch_{false};
  std::atomic<int> watches_{0};
};

class RegionReplicaFakeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    grpc::ServerBuilder builder;
    builder.RegisterService(&fake_);
    server_ = builder.BuildAndStart();
    ASSERT_NE(server_, nullptr);
    client_ = std::make_unique<Client>(server_->InProcessChannel(grpc::ChannelArguments()));
  }
  void TearDown() override {
    client_.reset();
    server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(1));
  }

  static std::map<core::TileKey, std::string> Held(const ReplicaSnapshot& snapshot) {
    std::map<core::TileKey, std::string> out;
    for (const auto& [key, tile] : *snapshot.tiles) out[key] = tile->parts.at(0).data;
    return out;
  }

  FakeQuery fake_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<Client> client_;
};

TEST_F(RegionReplicaFakeTest, AddsChangesAndDropsTilesVersionByVersion) {
  fake_.Commit({{Key(0), "a"}, {Key(1), "b"}});
  RegionReplicaOptions options;
  options.map_id = "lab";
  options.connect_wait = std::chrono::milliseconds(0);  // an in-process channel
  RegionReplica replica(*client_, options);
  std::mutex mu;
  std::vector<ReplicaUpdate> updates;
  replica.set_on_update([&](const ReplicaUpdate& u) {
    std::lock_guard<std::mutex> lock(mu);
    updates.push_back(u);
  });
  ASSERT_TRUE(replica.Start().ok());
  ASSERT_TRUE(replica.WaitForVersion(1, std::chrono::seconds(5)));
  EXPECT_EQ(Held(replica.snapshot()), (Contents{{Key(0), "a"}, {Key(1), "b"}}));
  fake_.Commit({{Key(0), "a2"}, {Key(2), "c"}});  // 0 changed, 1 dropped, 2 added
  ASSERT_TRUE(replica.WaitForVersion(2, std::chrono::seconds(5)));
  EXPECT_EQ(Held(replica.snapshot()), (Contents{{Key(0), "a2"}, {Key(2), "c"}}));
  replica.Stop();
  std::lock_guard<std::mutex> lock(mu);
  ASSERT_EQ(updates.size(), 2u);
  EXPECT_TRUE(updates[0].initial);
  EXPECT_EQ(updates[0].added.size(), 2u);
  const ReplicaUpdate& u = updates[1];
  EXPECT_FALSE(u.initial);
  EXPECT_EQ(u.from_version, 1);
  EXPECT_EQ(u.event_version, 2);
  EXPECT_EQ(u.commit_ns, 1);
  EXPECT_EQ(u.changed, std::vector<core::TileKey>{Key(0)});
  EXPECT_EQ(u.added, std::vector<core::TileKey>{Key(2)});
  EXPECT_EQ(u.removed, std::vector<core::TileKey>{Key(1)});
  EXPECT_EQ(u.unchanged, 0u);
}

TEST_F(RegionReplicaFakeTest, ABrokenWatchIsResumedFromTheReplicasVersion) {
  RegionReplicaOptions options;
  options.map_id = "lab";
  options.connect_wait = std::chrono::milliseconds(0);  // an in-process channel
  options.backoff.initial_backoff = std::chrono::milliseconds(10);
  RegionReplica replica(*client_, options);
  std::atomic<int> errors{0};
  replica.set_on_error([&](const absl::Status& s, std::chrono::milliseconds) {
    EXPECT_TRUE(absl::IsUnavailable(s)) << s;
    ++errors;
  });
  ASSERT_TRUE(replica.Start().ok());
  ASSERT_TRUE(replica.WaitForVersion(0, std::chrono::seconds(5)));
  fake_.BreakNextWatch();
  fake_.Commit({{Key(5), "x"}});
  fake_.Commit({{Key(5), "x"}, {Key(6), "y"}});
  ASSERT_TRUE(replica.WaitForVersion(2, std::chrono::seconds(5)))
      << replica.version() << " " << errors.load() << " " << fake_.watches() << " "
      << replica.last_error();
  EXPECT_EQ(Held(replica.snapshot()), (Contents{{Key(5), "x"}, {Key(6), "y"}}));
  EXPECT_GE(errors.load(), 1);
  EXPECT_GE(fake_.watches(), 2);
  EXPECT_TRUE(replica.running());
  replica.Stop();
  EXPECT_FALSE(replica.running());
  EXPECT_TRUE(replica.final_status().ok());
}

TEST_F(RegionReplicaFakeTest, StopEndsAnIdleWatchPromptly) {
  RegionReplicaOptions options;
  options.map_id = "lab";
  options.connect_wait = std::chrono::milliseconds(0);  // an in-process channel
  RegionReplica replica(*client_, options);
  ASSERT_TRUE(replica.Start().ok());
  ASSERT_TRUE(replica.WaitForVersion(0, std::chrono::seconds(5)));
  const auto start = std::chrono::steady_clock::now();
  replica.Stop();
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(1));
}

}  // namespace
}  // namespace hybridmap::client
