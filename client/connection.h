// How a client reaches a hybridmapd: its bearer token and TLS (docs/security.md).
//
// The token goes with every call as `authorization: Bearer <token>` metadata (a client
// interceptor, so plaintext loopback servers get it too; gRPC's own call credentials are refused on
// a plaintext channel). With tls_ca the channel is TLS and the server's certificate must be signed
// by that CA; tls_cert + tls_key add the client's certificate (mutual TLS).
#ifndef HYBRIDMAP_CLIENT_CONNECTION_H_
#define HYBRIDMAP_CLIENT_CONNECTION_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"

namespace grpc {
class Channel;
}  // namespace grpc

namespace hybridmap::client {

inline constexpr char kTokenEnvVar[] = "HYBRIDMAP_TOKEN";
inline constexpr char kTlsCaEnvVar[] = "HYBRIDMAP_TLS_CA";
inline constexpr char kTlsCertEnvVar[] = "HYBRIDMAP_TLS_CERT";
inline constexpr char kTlsKeyEnvVar[] = "HYBRIDMAP_TLS_KEY";

struct ConnectionOptions {
  std::string token;   // sent with every call; empty: none
  std::string tls_ca;  // PEM file of the CA that signed the server's certificate; empty: plaintext
  std::string tls_cert;  // PEM file of the client's certificate (mutual TLS), with tls_key
  std::string tls_key;
};

// $HYBRIDMAP_TOKEN, $HYBRIDMAP_TLS_CA, $HYBRIDMAP_TLS_CERT, $HYBRIDMAP_TLS_KEY (unset: empty).
ConnectionOptions ConnectionOptionsFromEnvironment();

// A channel to `address` ("host:port") with `options`. Connects lazily. INVALID_ARGUMENT naming a
// file that cannot be read, or tls_cert without tls_key (or the reverse), or a certificate without
// tls_ca.
absl::StatusOr<std::shared_ptr<grpc::Channel>> CreateChannel(const std::string& address,
                                                             const ConnectionOptions& options);

}  // namespace hybridmap::client

#endif  // HYBRIDMAP_CLIENT_CONNECTION_H_
