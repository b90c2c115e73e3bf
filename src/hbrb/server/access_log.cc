#include "hbrb/server/access_log.h"

#include <google/protobuf/message_lite.h>
#include <grpcpp/server_context.h>
#include <grpcpp/support/byte_buffer.h>
#include <spdlog/spdlog.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <string>
#include <string_view>

#include "hbrb/rpc/convert.h"
#include "hbrb/server/metrics.h"

namespace hbrb::server {
namespace {

using Clock = std::chrono::steady_clock;
using grpc::experimental::InterceptionHookPoints;

constexpr std::string_view kOwnServices = "/hbrb.v1.";

class AccessLogInterceptor final : public grpc::experimental::Interceptor {
 public:
  explicit AccessLogInterceptor(grpc::experimental::ServerRpcInfo* info)
      : info_(info),
        start_(Clock::now()),
        own_service_(std::string_view(info->method()).rfind(kOwnServices, 0) == 0) {}

  ~AccessLogInterceptor() override {
    // A call torn down without a status sent (cancelled on the way).
    if (!logged_) Write(grpc::Status(grpc::StatusCode::CANCELLED, "no status sent"));
  }

  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::POST_RECV_MESSAGE)) {
      const void* message = methods->GetRecvMessage();
      if (message != nullptr && own_service_) {
        // The services of hbrb.v1 receive generated protobuf messages, whose
        // MessageLite base is at their address.
        received_.fetch_add(
            static_cast<const google::protobuf::MessageLite*>(message)->ByteSizeLong(),
            std::memory_order_relaxed);
      } else if (message != nullptr) {
        received_known_ = false;  // gRPC's own services may receive raw buffers.
      }
    }
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_MESSAGE)) {
      // Serialised here once; gRPC sends this buffer.
      if (const grpc::ByteBuffer* buffer = methods->GetSerializedSendMessage()) {
        sent_.fetch_add(buffer->Length(), std::memory_order_relaxed);
      }
    }
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_STATUS)) {
      Write(methods->GetSendStatus());
      logged_ = true;
    }
    methods->Proceed();
  }

 private:
  void Write(const grpc::Status& status) const {
    if (!spdlog::should_log(spdlog::level::info)) return;
    std::string_view method = info_->method();
    // hbrb.v1's methods by the names the metrics use; others in full.
    method = own_service_ ? method.substr(method.rfind('/') + 1) : method.substr(1);
    const double millis = std::chrono::duration<double, std::milli>(Clock::now() - start_).count();
    const std::string received = received_known_ ? std::to_string(received_.load()) : "?";
    const std::string peer = info_->server_context()->peer();
    if (status.ok()) {
      spdlog::info("call {} from {}: OK in {:.3f} ms, {} -> {} bytes", method, peer, millis,
                   received, sent_.load());
    } else {
      spdlog::info("call {} from {}: {} in {:.3f} ms, {} -> {} bytes: {}", method, peer,
                   StatusCodeName(status.error_code()), millis, received, sent_.load(),
                   proto::Abbreviate(status.error_message(), 256));
    }
  }

  grpc::experimental::ServerRpcInfo* info_;
  const Clock::time_point start_;
  const bool own_service_;
  // A stream's reads and writes may be intercepted on different threads.
  std::atomic<std::uint64_t> received_{0};
  std::atomic<bool> received_known_{true};
  std::atomic<std::uint64_t> sent_{0};
  std::atomic<bool> logged_{false};
};

class AccessLogFactory final : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  grpc::experimental::Interceptor* CreateServerInterceptor(
      grpc::experimental::ServerRpcInfo* info) override {
    return new AccessLogInterceptor(info);
  }
};

}  // namespace

std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface> MakeAccessLogFactory() {
  return std::make_unique<AccessLogFactory>();
}

}  // namespace hbrb::server
