// The one gate every handler passes first: who the call is (its `authorization: Bearer` metadata,
// never a request field) and whether MethodRules() lets it do what it asks. Refusals and admin
// actions go to the audit trail. docs/security.md describes the model.
//
// Thread safety: every method may be called from any RPC thread at once; the store serialises its
// own calls (it should be a connection of its own, so that tokens are never read behind a scan's
// fsync).
#ifndef HYBRIDMAP_SERVICE_ACCESS_CONTROL_H_
#define HYBRIDMAP_SERVICE_ACCESS_CONTROL_H_

#include <grpcpp/server_context.h>

#include <cstdint>
#include <map>
#include <memory>
#include <string>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/synchronization/mutex.h"
#include "service/access_policy.h"
#include "service/ingest_quota.h"
#include "service/status.h"
#include "storage/map_store.h"

namespace hybridmap::service {

inline constexpr size_t kDefaultAuditKeepRows = 100'000;
// Refused calls recorded per second at most; more are counted, and the count recorded with the
// next one, so that a flood of bad tokens cannot turn into a flood of database writes.
inline constexpr int kDefaultAuditRefusalsPerSecond = 20;
// A token's last use is written at most this often (ns).
inline constexpr int64_t kTokenTouchIntervalNs = 60'000'000'000;
// The principal of the configured admin token and of every call while authentication is off.
inline constexpr char kBootstrapPrincipal[] = "bootstrap";
inline constexpr char kAnonymousPrincipal[] = "anonymous";
// The message of an admin action's audit row until the action's outcome replaces it.
inline constexpr char kActionBegun[] =
    "begun; no outcome recorded (the server stopped during the action, or its outcome could not "
    "be written): it may have been done";

struct AccessOptions {
  // Off: every call is an admin ("anonymous"); nothing is checked or recorded.
  bool enabled = false;
  // SHA-256 of the configured admin token (--admin-token-file, $HYBRIDMAP_ADMIN_TOKEN); empty:
  // none, only stored tokens.
  std::string bootstrap_sha256;
  size_t audit_keep_rows = kDefaultAuditKeepRows;
  int audit_refusals_per_second = kDefaultAuditRefusalsPerSecond;
  // Ingest streams one token may have open at once (0: no limit). The configured admin token
  // counts as one token.
  int max_streams_per_token = 0;
  // WatchMap streams one token may have open at once (0: no limit), apart from its ingest
  // streams: watchers that never read cannot fill the server's cap for everyone else.
  int max_watchers_per_token = 0;
  // Scans one token may upload per second (0: no limit), in bursts of at most
  // max_scan_burst_per_token (0: one second's worth), and payload bytes per 24 h (0: no limit):
  // IngestQuotas, in memory (a restart resets them).
  double max_scans_per_second_per_token = 0.0;
  int max_scan_burst_per_token = 0;
  int64_t max_ingest_bytes_per_day_per_token = 0;
};

// What a stream refused by its quota is told to wait before it tries again (ms).
inline constexpr int kQuotaRetryAfterMs = 2000;

class AccessControl {
 public:
  // `store` keeps the tokens and the audit trail; not owned; may be null only when disabled.
  AccessControl(storage::MapStore* store, AccessOptions options);
  // Authentication off, no store: what handlers built without a gate (in-process tests) use.
  static AccessControl& Disabled();

  bool enabled() const { return options_.enabled; }
  storage::MapStore* store() const { return store_; }

  // The call's principal when it may call `method` about `map_id` as `robot_id` (MethodRules()).
  // UNAUTHENTICATED: no token, or an unknown, revoked or expired one; PERMISSION_DENIED: outside
  // its role or scope. Refusals are recorded in the audit trail.
  absl::StatusOr<Principal> Check(const grpc::ServerContextBase& context, absl::string_view method,
                                  absl::string_view map_id = {},
                                  absl::string_view robot_id = {}) const;
  // The first half of Check: the token and the role, not the scope (a stream whose scope comes
  // with each message: then CheckScope for each).
  absl::StatusOr<Principal> Admit(const grpc::ServerContextBase& context,
                                  absl::string_view method) const;
  absl::Status CheckScope(const grpc::ServerContextBase& context, const Principal& principal,
                          absl::string_view method, absl::string_view map_id,
                          absl::string_view robot_id) const;
  // An admin action (a rule with `audited`) fails closed: its audit row is committed *before*
  // the action runs (BeginAction, code UNKNOWN, message kActionBegun), and the action is not
  // done when that row cannot be written; the row then gets the action's outcome
  // (FinishAction). A row left at kActionBegun is an action whose outcome was not recorded (the
  // server stopped during it, or the outcome could not be written): it may have been done.
  //
  // The row's id (0 with authentication off: nothing recorded). UNAVAILABLE ("audit trail
  // cannot be written: ...; the action was not done") when the store refused the row: the caller
  // must not do the action and answers this status.
  absl::StatusOr<int64_t> BeginAction(const grpc::ServerContextBase& context,
                                      const Principal& principal, absl::string_view method,
                                      absl::string_view target) const;
  // Gives row `row` (BeginAction's) the outcome and `target` (the token an action made, or the
  // request's target again); returns `outcome`. A failure to write it is logged, not answered:
  // the action is done whatever the trail says, and its row still says it was begun.
  grpc::Status FinishAction(int64_t row, absl::string_view target,
                            const grpc::Status& outcome) const;

  // A unary handler's gate: Check(context, method, map_id), then `body()` (a grpc::Status) only
  // when allowed; an admin action only once its audit row is written (BeginAction), and the row
  // then gets its outcome. The refusal's status otherwise.
  template <typename Body>
  grpc::Status Gate(const grpc::ServerContextBase& context, absl::string_view method,
                    absl::string_view map_id, Body&& body) const {
    absl::StatusOr<Principal> principal = Check(context, method, map_id);
    if (!principal.ok()) return ToGrpcStatus(principal.status());
    const MethodRule* rule = FindMethodRule(method);
    if (rule == nullptr || !rule->audited) return body();
    absl::StatusOr<int64_t> row = BeginAction(context, *principal, method, map_id);
    if (!row.ok()) return ToGrpcStatus(row.status());
    return FinishAction(*row, map_id, body());
  }

  // A stream of `principal` opens (method `method`): the quota of open streams per token
  // (AccessOptions::max_streams_per_token; for Query/WatchMap max_watchers_per_token, counted
  // apart). The returned handle holds its place until destroyed.
  // RESOURCE_EXHAUSTED, saying to retry in kQuotaRetryAfterMs, when the token has its limit open
  // already (audited as a refusal); the caller adds wire::kRetryAfterMsKey to the answer. No limit
  // with authentication off.
  absl::StatusOr<std::shared_ptr<void>> OpenStream(const grpc::ServerContextBase& context,
                                                   const Principal& principal,
                                                   absl::string_view method) const;

  // A scan of `principal` arrives (its header, before its bytes; `target` names it in the audit
  // trail): the ingest quotas of its token (AccessOptions::max_scans_per_second_per_token,
  // max_ingest_bytes_per_day_per_token). The charge, which the caller gives back with
  // ReturnScanCharge unless the scan is newly stored; or RESOURCE_EXHAUSTED naming the quota
  // (audited as a refusal), nothing taken, and *retry_after_ms the wait the caller adds as
  // wire::kRetryAfterMsKey (0: no wait helps, add none). No limit with authentication off.
  absl::StatusOr<ScanCharge> AdmitScan(const grpc::ServerContextBase& context,
                                       const Principal& principal, absl::string_view method,
                                       absl::string_view target, int64_t payload_bytes,
                                       int64_t* retry_after_ms) const;
  void ReturnScanCharge(const Principal& principal, const ScanCharge& charge) const;

  // Drops what is known of a token (after the store changed it: a revocation), so that its next
  // call reads it again. Stored tokens are otherwise read once: this process is the database's
  // only server (storage::ProcessLock), so nobody else changes them.
  void Forget(const std::string& token_id) const;

  // The principal of a bearer token, as Admit finds it (no role check, nothing recorded).
  // `known_id`, when given, is set to the token's id once its secret matched (a revoked or
  // expired token is still known: the audit names it).
  absl::StatusOr<Principal> Authenticate(absl::string_view token,
                                         std::string* known_id = nullptr) const;

 private:
  absl::StatusOr<Principal> PrincipalOf(const grpc::ServerContextBase& context,
                                        std::string* known_id) const;
  absl::StatusOr<Principal> StoredPrincipal(absl::string_view token, std::string* known_id) const;
  // The stored token `token_id`, from tokens_ or the store (then kept). NOT_FOUND.
  absl::StatusOr<storage::AccessTokenRecord> Lookup(const std::string& token_id) const;
  void TouchLater(const std::string& token_id, int64_t now_ns) const;
  // Refusal `status` of a call by `principal` ("" unknown): audited (rate-bounded) and returned.
  absl::Status Refuse(const grpc::ServerContextBase& context, absl::string_view principal,
                      absl::string_view method, absl::string_view target,
                      const absl::Status& status) const;
  void Append(storage::AuditRecord record) const;

  storage::MapStore* const store_;
  const AccessOptions options_;
  mutable absl::Mutex mu_;
  mutable std::map<std::string, storage::AccessTokenRecord> tokens_ ABSL_GUARDED_BY(mu_);
  mutable std::map<std::string, int64_t> touched_ns_ ABSL_GUARDED_BY(mu_);
  mutable int64_t refusal_second_ ABSL_GUARDED_BY(mu_) = 0;
  mutable int refusals_this_second_ ABSL_GUARDED_BY(mu_) = 0;
  mutable uint64_t refusals_unrecorded_ ABSL_GUARDED_BY(mu_) = 0;
  // By token id (WatchMap streams by "watch:" and the token id).
  mutable std::map<std::string, int> open_streams_ ABSL_GUARDED_BY(mu_);
  mutable IngestQuotas ingest_quotas_;  // thread-safe on its own
};

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_ACCESS_CONTROL_H_
