#include "service/access_token.h"

#include <openssl/crypto.h>
#include <openssl/rand.h>
#include <openssl/sha.h>

#include <chrono>

#include "absl/strings/ascii.h"
#include "absl/strings/escaping.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"

namespace hybridmap::service {
namespace {

constexpr size_t kIdBytes = 8;       // 16 hex digits
constexpr size_t kSecretBytes = 32;  // 64 hex digits
constexpr absl::string_view kPrefix = "hm_";

bool IsLowerHex(absl::string_view s, size_t digits) {
  if (s.size() != digits) return false;
  for (char c : s) {
    if (!absl::ascii_isdigit(c) && (c < 'a' || c > 'f')) return false;
  }
  return true;
}

absl::StatusOr<std::string> RandomHex(size_t bytes) {
  std::string raw(bytes, '\0');
  if (RAND_bytes(reinterpret_cast<unsigned char*>(raw.data()), static_cast<int>(bytes)) != 1) {
    return absl::InternalError("the random generator (OpenSSL RAND_bytes) failed");
  }
  return absl::BytesToHexString(raw);
}

}  // namespace

absl::StatusOr<NewToken> MakeToken() {
  absl::StatusOr<std::string> id = RandomHex(kIdBytes);
  if (!id.ok()) return id.status();
  absl::StatusOr<std::string> secret = RandomHex(kSecretBytes);
  if (!secret.ok()) return secret.status();
  NewToken token;
  token.token_id = *id;
  token.secret_sha256 = Sha256(*secret);
  token.token = absl::StrCat(kPrefix, *id, "_", *secret);
  return token;
}

bool SplitToken(absl::string_view token, std::string* token_id, std::string* secret) {
  if (!absl::ConsumePrefix(&token, kPrefix)) return false;
  const size_t underscore = token.find('_');
  if (underscore == absl::string_view::npos) return false;
  const absl::string_view id = token.substr(0, underscore);
  const absl::string_view rest = token.substr(underscore + 1);
  if (!IsLowerHex(id, 2 * kIdBytes) || !IsLowerHex(rest, 2 * kSecretBytes)) return false;
  *token_id = std::string(id);
  *secret = std::string(rest);
  return true;
}

std::string Sha256(absl::string_view bytes) {
  std::string digest(SHA256_DIGEST_LENGTH, '\0');
  SHA256(reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size(),
         reinterpret_cast<unsigned char*>(digest.data()));
  return digest;
}

bool SameDigest(absl::string_view a, absl::string_view b) {
  if (a.size() != SHA256_DIGEST_LENGTH || b.size() != SHA256_DIGEST_LENGTH) return false;
  return CRYPTO_memcmp(a.data(), b.data(), SHA256_DIGEST_LENGTH) == 0;
}

int64_t WallClockNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

absl::string_view BearerToken(absl::string_view header) {
  // The scheme is case-insensitive (RFC 6750 / 7235).
  constexpr absl::string_view kScheme = "bearer ";
  if (header.size() <= kScheme.size() ||
      !absl::EqualsIgnoreCase(header.substr(0, kScheme.size()), kScheme)) {
    return {};
  }
  return absl::StripAsciiWhitespace(header.substr(kScheme.size()));
}

}  // namespace hybridmap::service
