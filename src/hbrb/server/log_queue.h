// The daemon's log: lines are written to stdout by one thread of their own,
// from a bounded queue, so that a reader that stops draining the output (a
// full pipe, a stopped terminal) never holds a call or a server thread. When
// the queue is full the oldest lines are dropped, and counted.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>

namespace hbrb::server {

// Lines the queue holds (about 100 bytes each) before it drops the oldest.
inline constexpr std::size_t kLogQueueLines = 8192;

// Makes the default spdlog logger asynchronous (stdout, the same format and
// level), with a queue of `queue_lines`. Call once, before any other thread
// logs; the writer thread starts here and inherits the caller's signal mask.
void UseLogQueue(std::size_t queue_lines = kLogQueueLines);

// Lines dropped because the queue was full; 0 without a queue.
std::uint64_t DroppedLogLines();

// Waits at most `timeout` for the queued lines to be written. False when
// some are still queued (the output is not being read): the caller may then
// end the process without joining the writer.
bool DrainLogQueue(std::chrono::milliseconds timeout);

}  // namespace hbrb::server
