#include "service/access_control.h"

#include <spdlog/spdlog.h>

#include <chrono>
#include <utility>

#include "absl/strings/str_cat.h"
#include "service/access_token.h"

namespace hybridmap::service {
namespace {

constexpr absl::string_view kAuthorizationKey = "authorization";
constexpr int64_t kNsPerSecond = 1'000'000'000;
// Its streams have their own quota per token (AccessOptions::max_watchers_per_token).
constexpr absl::string_view kWatchMapMethod = "/hybridmap.v1.Query/WatchMap";

// The one `authorization` value of the call; empty when absent. Several: INVALID.
absl::StatusOr<absl::string_view> AuthorizationOf(const grpc::ServerContextBase& context) {
  const auto& metadata = context.client_metadata();
  auto [first, last] =
      metadata.equal_range(grpc::string_ref(kAuthorizationKey.data(), kAuthorizationKey.size()));
  if (first == last) return absl::string_view();
  if (std::next(first) != last) {
    return absl::UnauthenticatedError("the call has more than one authorization header");
  }
  return absl::string_view(first->second.data(), first->second.size());
}

absl::Status NoToken() {
  return absl::UnauthenticatedError(
      "this server requires a token: send `authorization: Bearer <token>` (hybridmap --token, "
      "$HYBRIDMAP_TOKEN); an admin makes one with `hybridmap admin token create`");
}

absl::Status UnknownToken() {
  return absl::UnauthenticatedError("the token is not known to this server");
}

}  // namespace

AccessControl::AccessControl(storage::MapStore* store, AccessOptions options)
    : store_(store),
      options_(std::move(options)),
      ingest_quotas_({options_.max_scans_per_second_per_token, options_.max_scan_burst_per_token,
                      options_.max_ingest_bytes_per_day_per_token},
                     WallClockNs) {}

AccessControl& AccessControl::Disabled() {
  static AccessControl* disabled = new AccessControl(nullptr, AccessOptions{});
  return *disabled;
}

absl::StatusOr<Principal> AccessControl::Check(const grpc::ServerContextBase& context,
                                               absl::string_view method, absl::string_view map_id,
                                               absl::string_view robot_id) const {
  absl::StatusOr<Principal> principal = Admit(context, method);
  if (!principal.ok()) return principal;
  if (absl::Status s = CheckScope(context, *principal, method, map_id, robot_id); !s.ok()) return s;
  return principal;
}

absl::StatusOr<Principal> AccessControl::Admit(const grpc::ServerContextBase& context,
                                               absl::string_view method) const {
  if (!options_.enabled) return Principal{kAnonymousPrincipal, Role::kAdmin, "", {}};
  const MethodRule* rule = FindMethodRule(method);
  if (rule == nullptr) {
    // A handler named a method the table lacks: a programming error, refused (fail closed).
    return Refuse(context, "", method, "",
                  absl::InternalError(absl::StrCat(method, " has no access rule")));
  }
  std::string known_id;
  absl::StatusOr<Principal> principal = PrincipalOf(context, &known_id);
  if (!principal.ok()) return Refuse(context, known_id, method, "", principal.status());
  MethodRule role_only = *rule;  // the scope comes with the request: CheckScope
  role_only.scope = Scope::kNone;
  absl::Status allowed = Authorize(*principal, role_only, {}, {});
  if (!allowed.ok()) return Refuse(context, principal->token_id, method, "", allowed);
  return principal;
}

absl::Status AccessControl::CheckScope(const grpc::ServerContextBase& context,
                                       const Principal& principal, absl::string_view method,
                                       absl::string_view map_id, absl::string_view robot_id) const {
  if (!options_.enabled) return absl::OkStatus();
  const MethodRule* rule = FindMethodRule(method);
  if (rule == nullptr) {
    return Refuse(context, principal.token_id, method, map_id,
                  absl::InternalError(absl::StrCat(method, " has no access rule")));
  }
  absl::Status allowed = Authorize(principal, *rule, map_id, robot_id);
  if (allowed.ok()) return allowed;
  return Refuse(context, principal.token_id, method,
                robot_id.empty() ? std::string(map_id) : absl::StrCat(map_id, "/", robot_id),
                allowed);
}

absl::StatusOr<int64_t> AccessControl::BeginAction(const grpc::ServerContextBase& context,
                                                   const Principal& principal,
                                                   absl::string_view method,
                                                   absl::string_view target) const {
  if (!options_.enabled || store_ == nullptr) return 0;
  storage::AuditRecord record;
  record.principal = principal.token_id;
  record.method = std::string(method);
  record.target = std::string(target);
  record.peer = context.peer();
  record.code = static_cast<int>(grpc::StatusCode::UNKNOWN);
  record.message = kActionBegun;
  absl::StatusOr<int64_t> row = store_->AppendAudit(record, options_.audit_keep_rows);
  if (row.ok()) return row;
  spdlog::error("{}: {} by {} not done: the audit trail cannot be written: {}", context.peer(),
                std::string(method), principal.token_id, std::string(row.status().message()));
  return absl::UnavailableError(absl::StrCat(
      "audit trail cannot be written: ", row.status().message(), "; the action was not done"));
}

grpc::Status AccessControl::FinishAction(int64_t row, absl::string_view target,
                                         const grpc::Status& outcome) const {
  if (row == 0 || store_ == nullptr) return outcome;
  const absl::Status written = store_->SetAuditOutcome(
      row, std::string(target), static_cast<int>(outcome.error_code()), outcome.error_message());
  if (!written.ok()) {
    spdlog::error("audit row {} keeps no outcome (code {} \"{}\"): {}", row,
                  static_cast<int>(outcome.error_code()), outcome.error_message(),
                  std::string(written.message()));
  }
  return outcome;
}

absl::StatusOr<Principal> AccessControl::PrincipalOf(const grpc::ServerContextBase& context,
                                                     std::string* known_id) const {
  absl::StatusOr<absl::string_view> header = AuthorizationOf(context);
  if (!header.ok()) return header.status();
  if (header->empty()) return NoToken();
  const absl::string_view token = BearerToken(*header);
  if (token.empty()) {
    return absl::UnauthenticatedError("the authorization header is not `Bearer <token>`");
  }
  return Authenticate(token, known_id);
}

absl::StatusOr<Principal> AccessControl::Authenticate(absl::string_view token,
                                                      std::string* known_id) const {
  if (!options_.bootstrap_sha256.empty() && SameDigest(Sha256(token), options_.bootstrap_sha256)) {
    return Principal{kBootstrapPrincipal, Role::kAdmin, "", {}};
  }
  return StoredPrincipal(token, known_id);
}

absl::StatusOr<Principal> AccessControl::StoredPrincipal(absl::string_view token,
                                                         std::string* known_id) const {
  std::string token_id, secret;
  if (store_ == nullptr || !SplitToken(token, &token_id, &secret)) return UnknownToken();
  absl::StatusOr<storage::AccessTokenRecord> stored = Lookup(token_id);
  if (absl::IsNotFound(stored.status())) return UnknownToken();
  if (!stored.ok()) return stored.status();
  // The same answer for a wrong secret as for an unknown id: nothing to learn from it.
  if (!SameDigest(Sha256(secret), stored->secret_sha256)) return UnknownToken();
  if (known_id != nullptr) *known_id = token_id;
  const int64_t now_ns = WallClockNs();
  if (stored->revoked_ns != 0) {
    return absl::UnauthenticatedError(absl::StrCat("token ", token_id, " was revoked"));
  }
  if (stored->expires_ns != 0 && now_ns >= stored->expires_ns) {
    return absl::UnauthenticatedError(
        absl::StrCat("token ", token_id, " has expired; ask an admin for a new one"));
  }
  absl::StatusOr<Role> role = ParseRole(stored->role);
  if (!role.ok()) return absl::InternalError(absl::StrCat("token ", token_id, ": bad role"));
  TouchLater(token_id, now_ns);
  return Principal{token_id, *role, stored->robot_id, stored->maps};
}

absl::StatusOr<storage::AccessTokenRecord> AccessControl::Lookup(
    const std::string& token_id) const {
  {
    absl::MutexLock lock(&mu_);
    auto cached = tokens_.find(token_id);
    if (cached != tokens_.end()) return cached->second;
  }
  absl::StatusOr<storage::AccessTokenRecord> stored = store_->GetAccessToken(token_id);
  // Only tokens that exist are kept: unknown ids cost a lookup each, never memory.
  if (stored.ok()) {
    absl::MutexLock lock(&mu_);
    tokens_.emplace(token_id, *stored);
  }
  return stored;
}

absl::StatusOr<std::shared_ptr<void>> AccessControl::OpenStream(
    const grpc::ServerContextBase& context, const Principal& principal,
    absl::string_view method) const {
  const bool watch = method == kWatchMapMethod;
  const int limit = watch ? options_.max_watchers_per_token : options_.max_streams_per_token;
  if (!options_.enabled || limit <= 0) return std::shared_ptr<void>();
  const std::string id = absl::StrCat(watch ? "watch:" : "", principal.token_id);
  {
    absl::MutexLock lock(&mu_);
    int& open = open_streams_[id];
    if (open < limit) {
      ++open;
      return std::shared_ptr<void>(nullptr, [this, id](void*) {
        absl::MutexLock release(&mu_);
        auto it = open_streams_.find(id);
        if (it != open_streams_.end() && --it->second <= 0) open_streams_.erase(it);
      });
    }
  }
  return Refuse(context, principal.token_id, method, "",
                absl::ResourceExhaustedError(absl::StrCat(
                    "token ", principal.token_id, " has ", limit,
                    watch ? " WatchMap streams open, its limit (max_watchers_per_token)"
                          : " ingest streams open, its limit (max_streams_per_token)",
                    "; retry in ", kQuotaRetryAfterMs, " ms or end one")));
}

absl::StatusOr<ScanCharge> AccessControl::AdmitScan(const grpc::ServerContextBase& context,
                                                    const Principal& principal,
                                                    absl::string_view method,
                                                    absl::string_view target, int64_t payload_bytes,
                                                    int64_t* retry_after_ms) const {
  *retry_after_ms = 0;
  if (!options_.enabled) return ScanCharge{};
  absl::StatusOr<ScanCharge> charge =
      ingest_quotas_.Admit(principal.token_id, payload_bytes, retry_after_ms);
  if (charge.ok()) return charge;
  return Refuse(context, principal.token_id, method, target, charge.status());
}

void AccessControl::ReturnScanCharge(const Principal& principal, const ScanCharge& charge) const {
  if (options_.enabled) ingest_quotas_.Refund(principal.token_id, charge);
}

void AccessControl::Forget(const std::string& token_id) const {
  absl::MutexLock lock(&mu_);
  tokens_.erase(token_id);
}

void AccessControl::TouchLater(const std::string& token_id, int64_t now_ns) const {
  {
    absl::MutexLock lock(&mu_);
    int64_t& last = touched_ns_[token_id];
    if (last != 0 && now_ns - last < kTokenTouchIntervalNs) return;
    last = now_ns;
  }
  if (absl::Status s = store_->TouchAccessToken(token_id, now_ns); !s.ok()) {
    spdlog::warn("cannot record the use of token {}: {}", token_id, std::string(s.message()));
  }
}

absl::Status AccessControl::Refuse(const grpc::ServerContextBase& context,
                                   absl::string_view principal, absl::string_view method,
                                   absl::string_view target, const absl::Status& status) const {
  uint64_t unrecorded = 0;
  {
    absl::MutexLock lock(&mu_);
    const int64_t second = WallClockNs() / kNsPerSecond;
    if (second != refusal_second_) {
      refusal_second_ = second;
      refusals_this_second_ = 0;
    }
    if (++refusals_this_second_ > options_.audit_refusals_per_second) {
      ++refusals_unrecorded_;
      return status;
    }
    unrecorded = std::exchange(refusals_unrecorded_, 0);
  }
  spdlog::info("{}: {} refused: {}", context.peer(), std::string(method),
               std::string(status.message()));
  storage::AuditRecord record;
  record.principal = std::string(principal);
  record.method = std::string(method);
  record.target = std::string(target);
  record.peer = context.peer();
  record.code = static_cast<int>(status.code());
  record.message = unrecorded == 0 ? std::string(status.message())
                                   : absl::StrCat(status.message(), " (and ", unrecorded,
                                                  " earlier refusals not recorded)");
  Append(std::move(record));
  return status;
}

void AccessControl::Append(storage::AuditRecord record) const {
  if (store_ == nullptr) return;
  // A refusal is answered whether or not its row is written: refusing fails closed already.
  if (absl::StatusOr<int64_t> row = store_->AppendAudit(record, options_.audit_keep_rows);
      !row.ok()) {
    spdlog::warn("cannot record a refusal in the audit trail: {}",
                 std::string(row.status().message()));
  }
}

}  // namespace hybridmap::service
