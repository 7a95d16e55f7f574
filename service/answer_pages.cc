#include "service/answer_pages.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "google/protobuf/descriptor.h"
#include "google/protobuf/io/coded_stream.h"

namespace hybridmap::service {

absl::Status CheckFitsOneMessage(const google::protobuf::Message& answer, absl::string_view what,
                                 absl::string_view hint) {
  const size_t bytes = answer.ByteSizeLong();
  if (bytes <= engine::kMaxMessageBytes) return absl::OkStatus();
  return absl::ResourceExhaustedError(absl::StrCat(what, " is ", bytes, " bytes, above the ",
                                                   engine::kMaxMessageBytes >> 20,
                                                   " MiB message limit; ", hint));
}

AnswerPager::AnswerPager(std::unique_ptr<google::protobuf::Message> whole,
                         const std::vector<int>& fields, size_t page_bytes)
    : header_(std::move(whole)), items_(header_->New()), page_bytes_(page_bytes) {
  const google::protobuf::Descriptor* descriptor = header_->GetDescriptor();
  for (const int number : fields) {
    const google::protobuf::FieldDescriptor* field = descriptor->FindFieldByNumber(number);
    // A programming error, not a request's: every caller names fields of its own message.
    if (field == nullptr || !field->is_repeated() ||
        field->cpp_type() != google::protobuf::FieldDescriptor::CPPTYPE_MESSAGE) {
      continue;
    }
    fields_.push_back(field);
  }
  header_->GetReflection()->SwapFields(header_.get(), items_.get(), fields_);
  header_bytes_ = header_->ByteSizeLong();
}

void AnswerPager::Next(google::protobuf::Message* page) {
  started_ = true;
  page->CopyFrom(*header_);
  const google::protobuf::Reflection* reflection = items_->GetReflection();
  size_t bytes = header_bytes_;
  bool any = false;
  while (field_ < fields_.size()) {
    const google::protobuf::FieldDescriptor* field = fields_[field_];
    if (next_ >= reflection->FieldSize(*items_, field)) {
      ++field_;
      next_ = 0;
      continue;
    }
    const google::protobuf::Message& element =
        reflection->GetRepeatedMessage(*items_, field, next_);
    const size_t size = element.ByteSizeLong();
    // Tag (field numbers < 16: one byte), length, element.
    const size_t encoded = 1 + google::protobuf::io::CodedOutputStream::VarintSize64(size) + size;
    if (any && bytes + encoded > page_bytes_) return;
    reflection->AddMessage(page, field)->CopyFrom(element);
    bytes += encoded;
    any = true;
    ++next_;
  }
}

}  // namespace hybridmap::service
