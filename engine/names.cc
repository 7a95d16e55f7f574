#include "engine/names.h"

#include <cstddef>

#include "absl/strings/str_cat.h"

namespace hybridmap::engine {
namespace {

absl::Status ValidateChars(absl::string_view value, absl::string_view field, size_t max_len,
                           absl::string_view extra) {
  if (value.empty()) return absl::InvalidArgumentError(absl::StrCat(field, " is empty"));
  if (value.size() > max_len) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " is ", value.size(), " characters long; at most ", max_len));
  }
  for (char c : value) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    extra.find(c) != absl::string_view::npos;
    if (!ok) {
      return absl::InvalidArgumentError(absl::StrCat(
          field, " \"", value, "\" contains a character outside [A-Za-z0-9", extra, "]"));
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status ValidateName(absl::string_view value, absl::string_view field) {
  return ValidateChars(value, field, 64, "_.-");
}

absl::Status ValidateSessionId(absl::string_view value, absl::string_view field) {
  return ValidateChars(value, field, 128, "_.:/-");
}

}  // namespace hybridmap::engine
