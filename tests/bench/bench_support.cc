#include "bench_support.h"

#include <fstream>
#include <string>

namespace hbrb::bench {

namespace {
std::size_t StatusField(const std::string& name) {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind(name + ":", 0) == 0) return std::stoull(line.substr(name.size() + 1)) * 1024;
  }
  return 0;
}
}  // namespace

std::size_t CurrentRssBytes() { return StatusField("VmRSS"); }
std::size_t PeakRssBytes() { return StatusField("VmHWM"); }

}  // namespace hbrb::bench
