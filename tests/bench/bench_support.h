// Helpers for the benchmark programs.
#pragma once

#include <cstddef>

namespace hbrb::bench {

// Resident set size of this process now, and its peak, in bytes (from /proc).
std::size_t CurrentRssBytes();
std::size_t PeakRssBytes();

}  // namespace hbrb::bench
