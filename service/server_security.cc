#include "service/server_security.h"

#include <arpa/inet.h>
#include <grpcpp/security/tls_certificate_provider.h>
#include <grpcpp/security/tls_credentials_options.h>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "core/file_io.h"
#include "service/access_token.h"

namespace hybridmap::service {
namespace {

// The file's bytes, or INVALID_ARGUMENT naming the option and the file (a start-up error).
absl::StatusOr<std::string> ReadFile(const std::string& path, absl::string_view what) {
  absl::StatusOr<std::string> content = core::ReadFile(path);
  if (!content.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("cannot read ", what, " ", path));
  }
  return content;
}

}  // namespace

bool IsLoopbackListen(const std::string& listen) {
  const size_t colon = listen.rfind(':');
  const std::string host = colon == std::string::npos ? listen : listen.substr(0, colon);
  if (host == "localhost" || host == "[::1]") return true;
  // 127.0.0.0/8 as an address, not a host name that happens to start with "127.".
  in_addr v4{};
  return inet_pton(AF_INET, host.c_str(), &v4) == 1 && (ntohl(v4.s_addr) >> 24) == 127;
}

absl::StatusOr<std::string> ReadAdminToken(const DaemonOptions& options, const char* env_token) {
  std::string token;
  if (!options.admin_token_file.empty()) {
    absl::StatusOr<std::string> content = ReadFile(options.admin_token_file, "--admin-token-file");
    if (!content.ok()) return content.status();
    token = std::string(absl::StripAsciiWhitespace(*content));
  } else if (env_token != nullptr) {
    token = std::string(absl::StripAsciiWhitespace(env_token));
  }
  if (!token.empty() && token.size() < kMinBootstrapTokenBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat("the admin token (",
                     options.admin_token_file.empty() ? kAdminTokenEnvVar : "--admin-token-file",
                     ") has ", token.size(), " characters; use at least ", kMinBootstrapTokenBytes,
                     " random ones (e.g. `openssl rand -hex 32`)"));
  }
  return token;
}

absl::Status CheckExposure(const DaemonOptions& options, bool auth_enabled) {
  if (IsLoopbackListen(options.listen) || options.insecure) return absl::OkStatus();
  const bool tls = !options.tls_cert.empty();
  if (tls && auth_enabled) return absl::OkStatus();
  std::string missing;
  if (!tls) missing = "TLS (--tls-cert, --tls-key)";
  if (!auth_enabled) {
    absl::StrAppend(&missing, missing.empty() ? "" : " and ",
                    "an admin token (--admin-token-file or $", kAdminTokenEnvVar, ")");
  }
  return absl::FailedPreconditionError(absl::StrCat(
      "refusing to listen on ", options.listen, " (beyond loopback) without ", missing,
      ": anyone who reaches the port could read and change the maps. Add it, listen on "
      "127.0.0.1, or pass --insecure to accept the risk"));
}

absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> ServerCredentialsFor(
    const DaemonOptions& options) {
  if (options.tls_cert.empty()) return grpc::InsecureServerCredentials();
  // Read once here so that a wrong path fails the start, not every handshake.
  for (const auto& [path, what] :
       {std::pair<const std::string&, const char*>{options.tls_cert, "--tls-cert"},
        {options.tls_key, "--tls-key"},
        {options.tls_client_ca, "--tls-client-ca"}}) {
    if (path.empty()) continue;
    absl::StatusOr<std::string> content = ReadFile(path, what);
    if (!content.ok()) return content.status();
    if (content->find("-----BEGIN") == std::string::npos) {
      return absl::InvalidArgumentError(absl::StrCat(what, " ", path, " is not a PEM file"));
    }
  }
  auto provider =
      options.tls_client_ca.empty()
          ? std::make_shared<grpc::experimental::FileWatcherCertificateProvider>(
                options.tls_key, options.tls_cert, kTlsRefreshIntervalS)
          : std::make_shared<grpc::experimental::FileWatcherCertificateProvider>(
                options.tls_key, options.tls_cert, options.tls_client_ca, kTlsRefreshIntervalS);
  grpc::experimental::TlsServerCredentialsOptions tls(provider);
  tls.watch_identity_key_cert_pairs();
  if (!options.tls_client_ca.empty()) {
    tls.watch_root_certs();
    tls.set_cert_request_type(GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY);
  } else {
    tls.set_cert_request_type(GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE);
  }
  return grpc::experimental::TlsServerCredentials(tls);
}

}  // namespace hybridmap::service
