// Bounded answer messages (query.proto, "Message size"): no message of an answer is larger than
// the transport's 4 MiB (engine::kMaxMessageBytes). A unary answer that would be is refused with
// RESOURCE_EXHAUSTED naming its streamed form (CheckFitsOneMessage); a streamed form sends the
// same answer in pages of about kPageBytes (AnswerPager): copies of the answer's other fields, each
// with the next run of elements of its repeated message fields, so that the pages merged in order
// (protobuf MergeFrom) are the whole answer.
#ifndef HYBRIDMAP_SERVICE_ANSWER_PAGES_H_
#define HYBRIDMAP_SERVICE_ANSWER_PAGES_H_

#include <cstddef>
#include <memory>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "engine/ingest_limits.h"
#include "google/protobuf/message.h"

namespace hybridmap::service {

// The target size of one page of a streamed answer: well under the 4 MiB message limit, as a
// tile part (≤ 1 MiB) is.
inline constexpr size_t kPageBytes = size_t{1} << 20;

// OK when `answer` serialises to at most engine::kMaxMessageBytes; otherwise RESOURCE_EXHAUSTED:
// "<what> is N bytes, above the 4 MiB message limit; <hint>" (the hint names the streamed form).
absl::Status CheckFitsOneMessage(const google::protobuf::Message& answer, absl::string_view what,
                                 absl::string_view hint);

// Cuts one answer into pages. `fields`: the numbers of its repeated message fields to spread over
// the pages, in the order they are emptied (e.g. MapDiff: tiles, then objects).
class AnswerPager {
 public:
  AnswerPager(std::unique_ptr<google::protobuf::Message> whole, const std::vector<int>& fields,
              size_t page_bytes = kPageBytes);

  // True once every element has been handed out (never before the first page: an answer without
  // elements is one page of its other fields).
  bool done() const { return started_ && field_ >= fields_.size(); }
  // *page (of the answer's type) = the answer's other fields and the next elements: at least one
  // when any is left, more while the page stays within page_bytes.
  void Next(google::protobuf::Message* page);

 private:
  std::unique_ptr<google::protobuf::Message> header_;  // the answer without the paged fields
  std::unique_ptr<google::protobuf::Message> items_;   // only the paged fields
  std::vector<const google::protobuf::FieldDescriptor*> fields_;
  const size_t page_bytes_;
  size_t header_bytes_ = 0;
  bool started_ = false;
  size_t field_ = 0;  // fields_[field_] is being handed out
  int next_ = 0;      // its next element
};

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_ANSWER_PAGES_H_
