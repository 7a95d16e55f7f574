#include "core/isolated_call.h"

#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <stdexcept>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace hybridmap::core {
namespace {

using ::testing::HasSubstr;

TEST(IsolatedCallTest, ReturnsTheChildsBytesWhole) {
  std::string big(3 << 20, '\0');  // far beyond a pipe's buffer
  for (size_t i = 0; i < big.size(); ++i) big[i] = static_cast<char>(i * 7919 % 251);
  const absl::StatusOr<std::string> answer = RunIsolated([&big]() { return big; });
  ASSERT_TRUE(answer.ok()) << answer.status();
  EXPECT_EQ(*answer, big);
  EXPECT_EQ(*RunIsolated([]() { return std::string(); }), "");
}

TEST(IsolatedCallTest, ACrashInTheChildIsAnErrorOfTheCaller) {
  const absl::StatusOr<std::string> answer = RunIsolated([]() {
    raise(SIGSEGV);
    return std::string("unreachable");
  });
  EXPECT_EQ(answer.status().code(), absl::StatusCode::kInternal);
  EXPECT_THAT(answer.status().message(), HasSubstr("crashed (signal 11"));
  const absl::StatusOr<std::string> aborted = RunIsolated([]() {
    abort();
    return std::string();
  });
  EXPECT_THAT(aborted.status().message(), HasSubstr("signal 6"));
}

TEST(IsolatedCallTest, AnExceptionEndsTheChildWithAnError) {
  const absl::StatusOr<std::string> answer =
      RunIsolated([]() -> std::string { throw std::runtime_error("bad"); });
  EXPECT_EQ(answer.status().code(), absl::StatusCode::kInternal);
  EXPECT_THAT(answer.status().message(), HasSubstr("exit code 3"));
}

TEST(IsolatedCallTest, AChildBeyondItsMemoryBudgetEndsWithAnError) {
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  GTEST_SKIP() << "no address-space limit under ASan/TSan (core/isolated_call.h)";
#endif
  IsolatedCallLimits limits;
  limits.memory_budget_bytes = size_t{64} << 20;
  const absl::StatusOr<std::string> answer = RunIsolated(
      []() {
        std::string huge(size_t{1} << 30, 'x');  // 1 GiB, far beyond the budget
        return huge.substr(0, 1);
      },
      limits);
  EXPECT_EQ(answer.status().code(), absl::StatusCode::kInternal);
  EXPECT_THAT(answer.status().message(), HasSubstr("out of memory"));
  // Within the budget the same work answers.
  EXPECT_EQ(*RunIsolated([]() { return std::string(size_t{8} << 20, 'x').substr(0, 2); }, limits),
            "xx");
}

TEST(IsolatedCallTest, AChildRunningTooLongIsKilledAtTheDeadline) {
  const auto start = std::chrono::steady_clock::now();
  const absl::StatusOr<std::string> answer = RunIsolated(
      []() {
        sleep(30);
        return std::string("late");
      },
      IsolatedCallLimits{200, 0});
  const auto took = std::chrono::steady_clock::now() - start;
  EXPECT_EQ(answer.status().code(), absl::StatusCode::kDeadlineExceeded);
  EXPECT_LT(took, std::chrono::seconds(10));
}

}  // namespace
}  // namespace hybridmap::core
