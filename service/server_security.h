// hybridmapd's start-up decisions about security (docs/security.md): whether calls need a token,
// whether the listen address may be served as configured, and the transport credentials.
#ifndef HYBRIDMAP_SERVICE_SERVER_SECURITY_H_
#define HYBRIDMAP_SERVICE_SERVER_SECURITY_H_

#include <grpcpp/security/server_credentials.h>

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "service/daemon_options.h"

namespace hybridmap::service {

inline constexpr char kAdminTokenEnvVar[] = "HYBRIDMAP_ADMIN_TOKEN";

// True when `listen`'s host is a loopback address (127.0.0.0/8, [::1], localhost): only this
// machine can connect.
bool IsLoopbackListen(const std::string& listen);

// The configured admin token: the content of options.admin_token_file (surrounding whitespace
// removed), else `env_token` (may be null); "" when neither. INVALID_ARGUMENT: an unreadable file,
// or a token shorter than kMinBootstrapTokenBytes.
absl::StatusOr<std::string> ReadAdminToken(const DaemonOptions& options, const char* env_token);

// OK when the server may start: on loopback anything goes; beyond it, TLS and authentication are
// both needed unless options.insecure. FAILED_PRECONDITION saying what to add otherwise.
absl::Status CheckExposure(const DaemonOptions& options, bool auth_enabled);

// Insecure credentials without tls_cert; TLS from files re-read every kTlsRefreshIntervalS
// otherwise, requiring and verifying a client certificate when tls_client_ca is set.
// INVALID_ARGUMENT naming a certificate or key file that cannot be read.
absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> ServerCredentialsFor(
    const DaemonOptions& options);

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_SERVER_SECURITY_H_
