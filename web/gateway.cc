#include "web/gateway.h"

#include <cstdlib>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "client/client.h"
#include "client/hybrid_layers.h"
#include "client/object_history.h"
#include "web/json.h"

// After Eigen (client.h): httplib includes <resolv.h>, whose `_res` macro breaks Eigen's headers.
#include <httplib.h>

namespace hybridmap::web {
namespace {

using nlohmann::json;

// A map id in a path (the API's id alphabet, admin.proto).
constexpr char kMapRoute[] = R"(/api/maps/([A-Za-z0-9_.\-]{1,64}))";

int HttpStatus(absl::StatusCode code) {
  switch (code) {
    case absl::StatusCode::kInvalidArgument:
      return 400;
    case absl::StatusCode::kNotFound:
      return 404;
    case absl::StatusCode::kFailedPrecondition:
    case absl::StatusCode::kAlreadyExists:
      return 409;
    case absl::StatusCode::kOutOfRange:
      return 410;  // a version not (or no longer) kept
    case absl::StatusCode::kResourceExhausted:
      return 429;
    case absl::StatusCode::kUnavailable:
      return 502;
    case absl::StatusCode::kDeadlineExceeded:
      return 504;
    default:
      return 500;
  }
}

// httplib compresses "application/json" and "text/*" answers with brotli when the browser accepts
// it: seconds for a megabyte, for nothing on loopback. These types, with their charset, are not
// in its list.
constexpr char kJsonType[] = "application/json; charset=utf-8";
constexpr char kJavaScriptType[] = "application/javascript; charset=utf-8";

void SendError(const absl::Status& status, httplib::Response& res) {
  res.status = HttpStatus(status.code());
  res.set_content(json{{"error", std::string(status.message())},
                       {"code", absl::StatusCodeToString(status.code())}}
                      .dump(),
                  kJsonType);
}

void SendJson(const json& body, httplib::Response& res) {
  res.set_header("Cache-Control", "no-store");
  res.set_content(body.dump(), kJsonType);
}

// Query parameters, checked: an unparsable one is INVALID_ARGUMENT naming it.
class Params {
 public:
  explicit Params(const httplib::Request& req) : req_(req) {}
  absl::StatusOr<int64_t> Int(const std::string& name, int64_t fallback) const {
    if (!req_.has_param(name)) return fallback;
    int64_t v = 0;
    if (!absl::SimpleAtoi(req_.get_param_value(name), &v)) return Bad(name);
    return v;
  }
  absl::StatusOr<double> Double(const std::string& name, double fallback) const {
    if (!req_.has_param(name)) return fallback;
    double v = 0;
    if (!absl::SimpleAtod(req_.get_param_value(name), &v)) return Bad(name);
    return v;
  }
  absl::StatusOr<core::Layer> Layer(core::Layer fallback) const {
    if (!req_.has_param("layer")) return fallback;
    core::Layer layer;
    if (!core::ParseLayer(req_.get_param_value("layer"), &layer)) return Bad("layer");
    return layer;
  }
  absl::StatusOr<std::optional<client::BoundingBox>> Box() const {
    if (!req_.has_param("bbox")) return std::nullopt;
    const std::vector<std::string> parts = absl::StrSplit(req_.get_param_value("bbox"), ',');
    double v[6];
    if (parts.size() != 6) return Bad("bbox");
    for (size_t i = 0; i < 6; ++i) {
      if (!absl::SimpleAtod(parts[i], &v[i])) return Bad("bbox");
    }
    return client::BoundingBox{{v[0], v[1], v[2]}, {v[3], v[4], v[5]}};
  }

 private:
  absl::Status Bad(const std::string& name) const {
    return absl::InvalidArgumentError(
        absl::StrCat("query parameter ", name, "='", req_.get_param_value(name), "' is invalid"));
  }
  const httplib::Request& req_;
};

// Runs `body`, which answers or returns a status; a failed status becomes the JSON error.
using Handler = std::function<absl::Status(const httplib::Request&, httplib::Response&)>;
httplib::Server::Handler Guarded(Handler body) {
  return [body = std::move(body)](const httplib::Request& req, httplib::Response& res) {
    if (absl::Status s = body(req, res); !s.ok()) SendError(s, res);
  };
}

}  // namespace

struct Gateway::Impl {
  explicit Impl(GatewayOptions o)
      : options(std::move(o)), client(client::CreateChannel(options.server)) {}

  void Routes();
  absl::Status Tiles(const httplib::Request& req, httplib::Response& res);
  absl::Status TileBytes(const httplib::Request& req, httplib::Response& res);
  absl::Status Hybrid(const httplib::Request& req, httplib::Response& res, bool objects_only);
  absl::Status ObjectHistory(const httplib::Request& req, httplib::Response& res);
  absl::Status Models(const httplib::Request& req, httplib::Response& res);
  absl::Status ModelMesh(const httplib::Request& req, httplib::Response& res);
  absl::Status Trajectory(const httplib::Request& req, httplib::Response& res);
  absl::Status Grid(const httplib::Request& req, httplib::Response& res);
  absl::Status Diff(const httplib::Request& req, httplib::Response& res);
  absl::Status Events(const httplib::Request& req, httplib::Response& res);
  bool StreamEvents(const std::string& map_id, int64_t* from_version, httplib::DataSink& sink);

  GatewayOptions options;
  client::Client client;
  client::ObjectDiffCache object_diffs;  // /objects/history's diffs, across requests
  httplib::Server http;
  int port = 0;
};

void Gateway::Impl::Routes() {
  http.Get("/api/maps", Guarded([this](const httplib::Request&, httplib::Response& res) {
             absl::StatusOr<std::vector<client::MapSummary>> maps = client.ListMaps();
             if (!maps.ok()) return maps.status();
             SendJson(MapsJson(*maps), res);
             return absl::OkStatus();
           }));
  http.Get(kMapRoute, Guarded([this](const httplib::Request& req, httplib::Response& res) {
             absl::StatusOr<client::MapInfo> info = client.GetMapInfo(req.matches[1]);
             if (!info.ok()) return info.status();
             SendJson(MapInfoJson(*info), res);
             return absl::OkStatus();
           }));
  const auto route =
      [this](const std::string& tail,
             absl::Status (Impl::*method)(const httplib::Request&, httplib::Response&)) {
        http.Get(std::string(kMapRoute) + tail,
                 Guarded([this, method](const httplib::Request& req, httplib::Response& res) {
                   return (this->*method)(req, res);
                 }));
      };
  route("/tiles", &Impl::Tiles);
  route("/tile", &Impl::TileBytes);
  route("/objects/history", &Impl::ObjectHistory);
  route("/models", &Impl::Models);
  route(R"(/models/([A-Za-z0-9_.\-]{1,64})/mesh)", &Impl::ModelMesh);
  route("/trajectory", &Impl::Trajectory);
  route("/grid", &Impl::Grid);
  route("/diff", &Impl::Diff);
  route("/events", &Impl::Events);
  for (const bool objects_only : {false, true}) {
    http.Get(std::string(kMapRoute) + (objects_only ? "/objects" : "/hybrid"),
             Guarded([this, objects_only](const httplib::Request& req, httplib::Response& res) {
               return Hybrid(req, res, objects_only);
             }));
  }
}

absl::Status Gateway::Impl::Tiles(const httplib::Request& req, httplib::Response& res) {
  const Params p(req);
  client::TileQuery query;
  query.map_id = req.matches[1];
  absl::StatusOr<core::Layer> layer = p.Layer(core::Layer::kPoints);
  absl::StatusOr<int64_t> lod = p.Int("lod", 0);
  absl::StatusOr<int64_t> version = p.Int("version", 0);
  absl::StatusOr<std::optional<client::BoundingBox>> box = p.Box();
  for (const absl::Status& s : {layer.status(), lod.status(), version.status(), box.status()}) {
    if (!s.ok()) return s;
  }
  query.layer = *layer;
  query.lod = static_cast<int>(*lod);
  query.version = *version;
  query.bbox = *box;
  absl::StatusOr<client::TileList> list = client.ListTiles(query);
  if (!list.ok()) return list.status();
  SendJson(TileListJson(*list), res);
  return absl::OkStatus();
}

absl::Status Gateway::Impl::TileBytes(const httplib::Request& req, httplib::Response& res) {
  const Params p(req);
  absl::StatusOr<core::Layer> layer = p.Layer(core::Layer::kPoints);
  absl::StatusOr<int64_t> lod = p.Int("lod", 0), ix = p.Int("ix", 0), iy = p.Int("iy", 0),
                          iz = p.Int("iz", 0), version = p.Int("version", 0),
                          part = p.Int("part", 0);
  for (const absl::Status& s : {layer.status(), lod.status(), ix.status(), iy.status(), iz.status(),
                                version.status(), part.status()}) {
    if (!s.ok()) return s;
  }
  core::TileKey key;
  key.layer = *layer;
  key.lod = static_cast<uint8_t>(*lod);
  key.ix = static_cast<int32_t>(*ix);
  key.iy = static_cast<int32_t>(*iy);
  key.iz = static_cast<int32_t>(*iz);
  absl::StatusOr<client::Tile> tile = client.GetTile(req.matches[1], key, *version);
  if (!tile.ok()) return tile.status();
  if (*part < 0 || *part >= static_cast<int64_t>(tile->parts.size())) {
    return absl::NotFoundError(
        absl::StrCat("tile ", key.ToString(), " has ", tile->parts.size(), " parts"));
  }
  const client::TilePartData& data = tile->parts[static_cast<size_t>(*part)];
  res.set_header("X-Hybridmap-Version", std::to_string(tile->version));
  res.set_header("X-Hybridmap-Parts", std::to_string(tile->parts.size()));
  res.set_header("X-Hybridmap-Codec", data.codec);
  // A tile at a version never changes: the browser may keep it.
  if (*version > 0) res.set_header("Cache-Control", "max-age=3600, immutable");
  res.set_content(data.data, "application/octet-stream");
  return absl::OkStatus();
}

absl::Status Gateway::Impl::Hybrid(const httplib::Request& req, httplib::Response& res,
                                   bool objects_only) {
  absl::StatusOr<int64_t> version = Params(req).Int("version", 0);
  if (!version.ok()) return version.status();
  std::vector<core::Layer> layers = {core::Layer::kObjects};
  if (!objects_only)
    layers = {core::Layer::kStructure, core::Layer::kObjects, core::Layer::kMeshes};
  absl::StatusOr<client::FetchedHybridMap> fetched =
      client::FetchHybridLayers(client, req.matches[1], *version, layers);
  if (!fetched.ok()) return fetched.status();
  json body{{"map_id", std::string(req.matches[1])},
            {"version", fetched->version},
            {"objects", ObjectsJson(fetched->map.objects)}};
  if (!objects_only) {
    body["structure"] = StructureJson(fetched->map.planes);
    body["meshes"] = MeshesJson(fetched->map.meshes);
  }
  SendJson(body, res);
  return absl::OkStatus();
}

absl::Status Gateway::Impl::ObjectHistory(const httplib::Request& req, httplib::Response& res) {
  absl::StatusOr<int64_t> version = Params(req).Int("version", 0);
  if (!version.ok()) return version.status();
  absl::StatusOr<client::ObjectHistory> history =
      client::FetchObjectHistory(client, req.matches[1], *version, &object_diffs);
  if (!history.ok()) return history.status();
  json body = ObjectHistoryJson(*history);
  body["map_id"] = std::string(req.matches[1]);
  SendJson(body, res);
  return absl::OkStatus();
}

absl::Status Gateway::Impl::Models(const httplib::Request& req, httplib::Response& res) {
  absl::StatusOr<std::vector<client::ModelInfo>> models = client.ListModels(req.matches[1]);
  if (!models.ok()) return models.status();
  SendJson(json{{"map_id", std::string(req.matches[1])}, {"models", ModelsJson(*models)}}, res);
  return absl::OkStatus();
}

absl::Status Gateway::Impl::ModelMesh(const httplib::Request& req, httplib::Response& res) {
  absl::StatusOr<client::ModelMesh> model = client.GetModel(req.matches[1], req.matches[2]);
  if (!model.ok()) return model.status();
  res.set_header("X-Hybridmap-Class", model->class_name);
  res.set_header("X-Hybridmap-Mesh-Format", model->mesh_format);
  res.set_header("X-Hybridmap-Uploaded", model->uploaded ? "true" : "false");
  res.set_header("Cache-Control", "no-store");  // an uploaded model may be replaced
  res.set_content(model->mesh, "application/octet-stream");
  return absl::OkStatus();
}

absl::Status Gateway::Impl::Trajectory(const httplib::Request& req, httplib::Response& res) {
  absl::StatusOr<int64_t> version = Params(req).Int("version", 0);
  if (!version.ok()) return version.status();
  client::TrajectoryQuery query;
  query.map_id = req.matches[1];
  query.version = *version;
  absl::StatusOr<client::Trajectory> trajectory = client.GetTrajectory(query);
  if (!trajectory.ok()) return trajectory.status();
  SendJson(TrajectoryJson(*trajectory), res);
  return absl::OkStatus();
}

absl::Status Gateway::Impl::Grid(const httplib::Request& req, httplib::Response& res) {
  const Params p(req);
  absl::StatusOr<int64_t> version = p.Int("version", 0);
  absl::StatusOr<double> resolution = p.Double("resolution", 0.1), min_z = p.Double("min_z", 0),
                         max_z = p.Double("max_z", 0);
  for (const absl::Status& s :
       {version.status(), resolution.status(), min_z.status(), max_z.status()}) {
    if (!s.ok()) return s;
  }
  absl::StatusOr<client::MapInfo> info = client.GetMapInfo(req.matches[1]);
  if (!info.ok()) return info.status();
  if (info->bounds_empty()) {
    return absl::NotFoundError(absl::StrCat("map ", std::string(req.matches[1]), " has no points"));
  }
  client::GridQuery query;
  query.map_id = req.matches[1];
  query.bbox = {info->bounds_min, info->bounds_max};
  query.resolution_m = *resolution;
  query.min_z = *min_z;
  query.max_z = *max_z;
  query.version = *version;
  absl::StatusOr<client::OccupancyGrid> grid = client.GetOccupancyGrid(query);
  if (!grid.ok()) return grid.status();
  SendJson(GridJson(*grid), res);
  return absl::OkStatus();
}

absl::Status Gateway::Impl::Diff(const httplib::Request& req, httplib::Response& res) {
  const Params p(req);
  absl::StatusOr<int64_t> from = p.Int("from", 0), to = p.Int("to", 0);
  if (!from.ok()) return from.status();
  if (!to.ok()) return to.status();
  client::DiffQuery query;
  query.map_id = req.matches[1];
  query.from_version = *from;
  query.to_version = *to;
  absl::StatusOr<client::MapDiff> diff = client.GetDiff(query);
  if (!diff.ok()) return diff.status();
  SendJson(DiffJson(*diff), res);
  return absl::OkStatus();
}

// One slice of an event stream: WatchMap for options.watch_slice from *from_version, each event
// written as `event: version`; then a keep-alive comment. False when the browser has gone.
bool Gateway::Impl::StreamEvents(const std::string& map_id, int64_t* from_version,
                                 httplib::DataSink& sink) {
  client::WatchQuery query;
  query.map_id = map_id;
  query.from_version = *from_version;
  query.duration = options.watch_slice;
  bool open = true;
  const absl::Status status = client.WatchMap(query, [&](const client::MapEvent& e) {
    *from_version = std::max(*from_version, e.version);
    const std::string text = absl::StrCat("event: version\ndata: ", EventJson(e).dump(), "\n\n");
    open = sink.write(text.data(), text.size());
    return open;
  });
  if (!open) return false;
  if (!status.ok()) {
    const std::string text = absl::StrCat(
        "event: error\ndata: ", json{{"error", std::string(status.message())}}.dump(), "\n\n");
    sink.write(text.data(), text.size());
    return false;
  }
  static constexpr char kKeepAlive[] = ": keep-alive\n\n";
  return sink.write(kKeepAlive, sizeof(kKeepAlive) - 1);
}

absl::Status Gateway::Impl::Events(const httplib::Request& req, httplib::Response& res) {
  absl::StatusOr<int64_t> from = Params(req).Int("from_version", 0);
  if (!from.ok()) return from.status();
  // The map must exist before the stream starts: its errors are then HTTP errors, not events.
  if (absl::StatusOr<client::MapInfo> info = client.GetMapInfo(req.matches[1]); !info.ok()) {
    return info.status();
  }
  auto cursor = std::make_shared<int64_t>(*from);
  const std::string map_id = req.matches[1];
  res.set_header("Cache-Control", "no-store");
  res.set_chunked_content_provider("text/event-stream",
                                   [this, map_id, cursor](size_t, httplib::DataSink& sink) {
                                     if (!StreamEvents(map_id, cursor.get(), sink)) sink.done();
                                     return true;
                                   });
  return absl::OkStatus();
}

Gateway::Gateway(GatewayOptions options) : impl_(std::make_unique<Impl>(std::move(options))) {
  impl_->Routes();
  httplib::Server& http = impl_->http;
  http.set_file_extension_and_mimetype_mapping("wasm", "application/wasm");
  http.set_file_extension_and_mimetype_mapping("js", kJavaScriptType);
  if (!impl_->options.page_dir.empty()) http.set_mount_point("/", impl_->options.page_dir);
  if (!impl_->options.node_modules_dir.empty()) {
    for (const char* package : {"three", "draco3d"}) {
      http.set_mount_point(absl::StrCat("/vendor/", package),
                           absl::StrCat(impl_->options.node_modules_dir, "/", package));
    }
  }
}

Gateway::~Gateway() { Stop(); }

absl::StatusOr<int> Gateway::Bind() {
  httplib::Server& http = impl_->http;
  const GatewayOptions& o = impl_->options;
  const int port = o.listen_port == 0
                       ? http.bind_to_any_port(o.listen_host)
                       : (http.bind_to_port(o.listen_host, o.listen_port) ? o.listen_port : -1);
  if (port <= 0) {
    return absl::UnavailableError(
        absl::StrCat("cannot listen on ", o.listen_host, ":", o.listen_port));
  }
  impl_->port = port;
  return port;
}

absl::Status Gateway::Serve() {
  if (!impl_->http.listen_after_bind()) return absl::UnavailableError("the HTTP server stopped");
  return absl::OkStatus();
}

void Gateway::Stop() { impl_->http.stop(); }

}  // namespace hybridmap::web
