// libFuzzer target: hbrb.v1 messages from arbitrary bytes, converted to the
// library's types as the server (requests) and the client (responses) do,
// with the conversions of hbrb/rpc/convert.h.
//
// Input layout: byte 0 picks the message (modulo the number of kinds below),
// the rest is its protobuf wire encoding. An input that does not parse is
// skipped. A conversion either throws hbrb::Error or gives a value that
// converts back (ToProto) to a message that is accepted again and converts
// to the same message once more: compared as serialized bytes, so that NaN
// values compare equal to themselves. Anything else (a crash, a sanitizer
// report, another exception, a failed check) is a finding.
#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "fuzz_common.h"
#include "hbrb/loops/loop_detector.h"
#include "hbrb/rpc/convert.h"
#include "hbrb/v1/hbrb.pb.h"

namespace {

using hbrb::fuzzing::Check;
namespace v1 = hbrb::v1;
namespace proto = hbrb::proto;

std::string Bytes(const google::protobuf::Message& message) {
  std::string out;
  google::protobuf::io::StringOutputStream stream(&out);
  google::protobuf::io::CodedOutputStream coded(&stream);
  coded.SetSerializationDeterministic(true);
  Check(message.SerializeToCodedStream(&coded));
  coded.Trim();
  return out;
}

// A library value converted back and forth twice gives the same message.
template <typename Message, typename Convert, typename Back>
void RoundTrip(const Message& message, Convert convert, Back back) {
  Message first;
  back(convert(message), &first);  // May throw hbrb::Error: an answer.
  try {
    Message second;
    back(convert(first), &second);
    Check(Bytes(first) == Bytes(second));
  } catch (const hbrb::Error&) {
    std::abort();  // What the library wrote, it must read.
  }
}

// HBRB_FUZZ_VERBOSE=1 prints every refusal (to check seeds).
bool Verbose() {
  static const bool verbose = std::getenv("HBRB_FUZZ_VERBOSE") != nullptr;
  return verbose;
}

// Runs `convert`; an hbrb::Error is an answer.
template <typename Fn>
void Answer(Fn convert) {
  try {
    convert();
  } catch (const hbrb::Error& e) {
    if (Verbose()) std::fprintf(stderr, "fuzz_rpc_convert: refused: %s\n", e.what());
  }
}

void Bow(const v1::BowVector& bow, const std::string& field) {
  Answer([&] {
    RoundTrip(
        bow, [&](const v1::BowVector& m) { return proto::FromProto(m, field); },
        [](const hbrb::BowVector& b, v1::BowVector* out) { proto::ToProto(b, out); });
  });
}

void Descriptors(const std::string& bytes, const std::string& field) {
  Answer([&] {
    const std::size_t n = proto::DescriptorCount(bytes, field);
    Check(n * hbrb::kDescriptorBytes == bytes.size());
  });
}

void Frame(const v1::Frame& message) {
  Answer([&] {
    const hbrb::Frame frame = proto::FromProto(message, "frame");
    Check(frame.descriptors.size() % hbrb::kDescriptorBytes == 0);
    const std::size_t n = frame.descriptors.size() / hbrb::kDescriptorBytes;
    Check(frame.keypoints.empty() || frame.keypoints.size() == n);
    RoundTrip(
        message, [](const v1::Frame& m) { return proto::FromProto(m, "frame"); },
        [](const hbrb::Frame& f, v1::Frame* out) { proto::ToProto(f, out); });
    // As the detector stores it.
    if (frame.keypoints.size() == n) {
      const std::string geometry = hbrb::EncodeFrameGeometry(frame);
      Check(hbrb::EncodeFrameGeometry(hbrb::DecodeFrameGeometry(geometry, "geometry")) == geometry);
    }
  });
}

void LoopOptions(const v1::LoopOptions& message) {
  const hbrb::LoopDetectorOptions options = proto::FromProto(message);
  RoundTrip(
      message, [](const v1::LoopOptions& m) { return proto::FromProto(m); },
      [](const hbrb::LoopDetectorOptions& o, v1::LoopOptions* out) { proto::ToProto(o, out); });
  Answer([&] { options.Check(); });
}

void TrainOptions(const v1::TrainOptions& message) {
  Answer([&] {
    const hbrb::TrainingJobOptions options = proto::FromProto(message);
    Check(options.k >= 2 && options.k <= 255 && options.L >= 1 && options.L <= 10);
    Check(options.max_iterations >= 0 && options.threads >= 0);
    RoundTrip(
        message, [](const v1::TrainOptions& m) { return proto::FromProto(m); },
        [](const hbrb::TrainingJobOptions& o, v1::TrainOptions* out) { proto::ToProto(o, out); });
  });
}

void Scoring(v1::Scoring scoring) {
  Answer([&] {
    const auto converted = proto::FromProto(scoring);
    if (converted.has_value()) Check(proto::ToProto(*converted) == scoring);
  });
}

void Operand(const v1::ScoreOperand& operand, const std::string& field) {
  switch (operand.value_case()) {
    case v1::ScoreOperand::kBow:
      Bow(operand.bow(), field + ".bow");
      break;
    case v1::ScoreOperand::kDescriptors:
      Descriptors(operand.descriptors(), field + ".descriptors");
      break;
    case v1::ScoreOperand::VALUE_NOT_SET:
      break;
  }
}

void JobStatus(const v1::JobStatus& message) {
  Answer([&] {
    RoundTrip(
        message, [](const v1::JobStatus& m) { return proto::FromProto(m); },
        [](const hbrb::TrainingJob& j, v1::JobStatus* out) { proto::ToProto(j, out); });
  });
}

// One message kind: parses the bytes as it and converts it.
template <typename Message, typename Fn>
void Fuzz(const std::uint8_t* data, std::size_t size, Fn convert) {
  Message message;
  if (!message.ParseFromArray(data, static_cast<int>(size))) {
    if (Verbose()) {
      std::fprintf(stderr, "fuzz_rpc_convert: not a %s\n",
                   Message::descriptor()->full_name().c_str());
    }
    return;
  }
  if (Verbose()) {
    std::fprintf(stderr, "fuzz_rpc_convert: %s\n", message.ShortDebugString().c_str());
  }
  convert(message);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0 || size > (1u << 20)) return 0;
  const std::uint8_t kind = data[0];
  ++data;
  --size;
  switch (kind % 15) {
    // Requests, as the server converts them.
    case 0:
      Fuzz<v1::TransformRequest>(data, size, [](const v1::TransformRequest& m) {
        Descriptors(m.descriptors(), "descriptors");
      });
      break;
    case 1:
      Fuzz<v1::TransformBatchRequest>(data, size, [](const v1::TransformBatchRequest& m) {
        for (int i = 0; i < m.images_size(); ++i) {
          Descriptors(m.images(i).descriptors(), "images[" + std::to_string(i) + "].descriptors");
        }
      });
      break;
    case 2:
      Fuzz<v1::ScoreRequest>(data, size, [](const v1::ScoreRequest& m) {
        Operand(m.a(), "a");
        Operand(m.b(), "b");
        Scoring(m.scoring());
      });
      break;
    case 3:
      Fuzz<v1::AddEntryRequest>(data, size, [](const v1::AddEntryRequest& m) {
        if (m.has_bow()) Bow(m.bow(), "bow");
        if (m.content_case() == v1::AddEntryRequest::kDescriptors) {
          Descriptors(m.descriptors(), "descriptors");
        }
      });
      break;
    case 4:
      Fuzz<v1::QueryRequest>(data, size, [](const v1::QueryRequest& m) {
        if (m.has_bow()) Bow(m.bow(), "bow");
        if (m.query_case() == v1::QueryRequest::kDescriptors) {
          Descriptors(m.descriptors(), "descriptors");
        }
        const hbrb::DatabaseQueryOptions options = proto::QueryOptionsFromProto(m);
        Check(options.max_results >= 1);
        Check(!options.max_id.has_value() || *options.max_id > 0);
        RoundTrip(
            m, [](const v1::QueryRequest& q) { return proto::QueryOptionsFromProto(q); },
            [&m](const hbrb::DatabaseQueryOptions& o, v1::QueryRequest* out) {
              proto::ToProto(o, m.with_metadata(), out);
            });
      });
      break;
    case 5:
      Fuzz<v1::DetectLoopRequest>(data, size, [](const v1::DetectLoopRequest& m) {
        Frame(m.frame());
        LoopOptions(m.options());
      });
      break;
    case 6:
      Fuzz<v1::UploadTrainingRequest>(data, size, [](const v1::UploadTrainingRequest& m) {
        if (m.has_options()) TrainOptions(m.options());
        for (int i = 0; i < m.images_size(); ++i) {
          Descriptors(m.images(i), "images[" + std::to_string(i) + "]");
        }
      });
      break;
    case 7:
      Fuzz<v1::DownloadRequest>(data, size, [](const v1::DownloadRequest& m) {
        Answer([&] {
          const auto format = proto::FromProto(m.format());
          if (format.has_value()) Check(proto::ToProto(*format) == m.format());
        });
      });
      break;
    // Responses, as the client converts them.
    case 8:
      Fuzz<v1::InfoResponse>(data, size, [](const v1::InfoResponse& m) {
        Answer([&] {
          RoundTrip(
              m, [](const v1::InfoResponse& r) { return proto::FromProto(r); },
              [](const hbrb::VocabularyInfo& i, v1::InfoResponse* out) { proto::ToProto(i, out); });
        });
      });
      break;
    case 9:
      Fuzz<v1::TransformResponse>(data, size, [](const v1::TransformResponse& m) {
        Answer([&] {
          const hbrb::TransformResult result = proto::FromProto(m);
          v1::TransformResponse back;
          proto::ToProto(result.bow, back.mutable_bow());
          proto::ToProto(result.features, back.mutable_features());
          back.set_vocabulary_checksum(result.vocabulary_checksum);
          const hbrb::TransformResult again = proto::FromProto(back);
          Check(again.features == result.features);
          Check(again.vocabulary_checksum == result.vocabulary_checksum);
          Check(again.bow.size() == result.bow.size());
        });
        Bow(m.bow(), "bow");
      });
      break;
    case 10:
      Fuzz<v1::DetectLoopResponse>(data, size, [](const v1::DetectLoopResponse& m) {
        Answer([&] {
          RoundTrip(
              m, [](const v1::DetectLoopResponse& r) { return proto::FromProto(r); },
              [](const hbrb::LoopResult& l, v1::DetectLoopResponse* out) {
                proto::ToProto(l, out);
              });
        });
      });
      break;
    case 11:
      Fuzz<v1::JobStatus>(data, size, JobStatus);
      break;
    case 12:
      Fuzz<v1::ListJobsResponse>(data, size, [](const v1::ListJobsResponse& m) {
        for (const v1::JobStatus& job : m.jobs()) JobStatus(job);
      });
      break;
    case 13:
      Fuzz<v1::ListDatabasesResponse>(data, size, [](const v1::ListDatabasesResponse& m) {
        for (const v1::DatabaseInfo& info : m.databases()) {
          RoundTrip(
              info, [](const v1::DatabaseInfo& i) { return proto::FromProto(i); },
              [](const hbrb::DatabaseInfo& i, v1::DatabaseInfo* out) { proto::ToProto(i, out); });
        }
        for (const v1::UnavailableDatabase& database : m.unavailable()) {
          RoundTrip(
              database, [](const v1::UnavailableDatabase& u) { return proto::FromProto(u); },
              [](const hbrb::UnavailableDatabase& u, v1::UnavailableDatabase* out) {
                proto::ToProto(u, out);
              });
        }
      });
      break;
    case 14:
      Fuzz<v1::QueryResponse>(data, size, [](const v1::QueryResponse& m) {
        for (const v1::QueryResult& result : m.results()) {
          const hbrb::QueryHit hit = proto::FromProto(result);
          Check(hit.entry == result.entry_id() && hit.metadata == result.metadata());
        }
      });
      break;
  }
  return 0;
}
