#include "hbrb/server/log_queue.h"

#include <poll.h>
#include <spdlog/async.h>
#include <spdlog/async_logger.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <algorithm>
#include <memory>
#include <thread>

namespace hbrb::server {

void UseLogQueue(std::size_t queue_lines) {
  const spdlog::level::level_enum level = spdlog::get_level();
  spdlog::init_thread_pool(queue_lines, 1);
  auto sink = std::make_shared<spdlog::sinks::stdout_color_sink_mt>();
  auto logger =
      std::make_shared<spdlog::async_logger>("hbrb", std::move(sink), spdlog::thread_pool(),
                                             spdlog::async_overflow_policy::overrun_oldest);
  logger->set_level(level);
  spdlog::set_default_logger(std::move(logger));
}

std::uint64_t DroppedLogLines() {
  const std::shared_ptr<spdlog::details::thread_pool> pool = spdlog::thread_pool();
  return pool ? pool->overrun_counter() : 0;
}

bool DrainLogQueue(std::chrono::milliseconds timeout) {
  const std::shared_ptr<spdlog::details::thread_pool> pool = spdlog::thread_pool();
  if (!pool) return true;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (pool->queue_size() > 0) {
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  // The writer takes a line off the queue before writing it: the last one
  // may still be in its write, which ends once stdout takes bytes again.
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
      deadline - std::chrono::steady_clock::now());
  pollfd out{STDOUT_FILENO, POLLOUT, 0};
  const int ready = ::poll(&out, 1, static_cast<int>(std::max<std::int64_t>(left.count(), 0)));
  return ready > 0 && (out.revents & POLLOUT) != 0;
}

}  // namespace hbrb::server
