// Bearer tokens: `hm_<id>_<secret>`, 16 hex digits of public id and 64 of secret (256 random bits
// from OpenSSL's RAND_bytes). The store keeps the id and SHA-256(secret); a presented token is
// checked by recomputing the hash and comparing in constant time (CRYPTO_memcmp).
#ifndef HYBRIDMAP_SERVICE_ACCESS_TOKEN_H_
#define HYBRIDMAP_SERVICE_ACCESS_TOKEN_H_

#include <cstdint>
#include <string>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace hybridmap::service {

// A configured (bootstrap) admin token must be at least this long.
inline constexpr size_t kMinBootstrapTokenBytes = 16;

struct NewToken {
  std::string token_id;
  std::string secret_sha256;  // 32 bytes
  std::string token;          // what the client presents
};

// A fresh random token. INTERNAL when the random generator fails.
absl::StatusOr<NewToken> MakeToken();

// The id and secret of `token`; false when it is not of the hm_<id>_<secret> form.
bool SplitToken(absl::string_view token, std::string* token_id, std::string* secret);

// SHA-256 of `bytes`, 32 raw bytes.
std::string Sha256(absl::string_view bytes);

// a == b in time independent of where they differ (both must be 32 bytes; false otherwise).
bool SameDigest(absl::string_view a, absl::string_view b);

// The server clock, ns since the Unix epoch (token times, audit rows).
int64_t WallClockNs();

// The token of an `authorization: Bearer <token>` header value; empty when it is not that form.
absl::string_view BearerToken(absl::string_view header);

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_ACCESS_TOKEN_H_
