// The one command-line parser of every program (hbrb_server, hbrb_client and
// the tools): CLI11 with the project's conventions. Header-only; a program
// that includes it links CLI11 (header-only too).
#pragma once

#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <charconv>
#include <cstdint>
#include <filesystem>
#include <iostream>
#include <limits>
#include <string>
#include <system_error>
#include <type_traits>
#include <vector>

#include "hbrb/util/error.h"

namespace hbrb::cli {

// The command-line plumbing of every program (CLI11): usage formatting,
// error reporting with exit status 2 and close-name suggestions, decimal
// integers with overflow checks, and output-path checks.

// CLI11's help with the usage synopsis first ("usage: ..."), then the
// description, options, subcommands and footer.
class UsageFormatter : public CLI::Formatter {
 public:
  explicit UsageFormatter(std::string usage = {}) : usage_(std::move(usage)) {
    label("Usage", "usage");
  }
  std::string make_usage(const CLI::App* app, std::string name) const override {
    if (!usage_.empty() && app->get_parent() == nullptr) return usage_ + "\n";
    return CLI::Formatter::make_usage(app, std::move(name));
  }
  std::string make_help(const CLI::App* app, std::string name,
                        CLI::AppFormatMode mode) const override {
    if (mode == CLI::AppFormatMode::Sub) return make_expanded(app);
    std::string description = make_description(app);
    return make_usage(app, name) + (description.empty() ? "" : "\n" + description) +
           make_positionals(app) + make_groups(app, mode) + make_subcommands(app, mode) + "\n" +
           make_footer(app);
  }

 private:
  std::string usage_;
};

// Levenshtein distance, for suggestions.
inline std::size_t EditDistance(const std::string& a, const std::string& b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diagonal = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t above = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] != b[j - 1] ? 1 : 0)});
      diagonal = above;
    }
  }
  return row[b.size()];
}

// Every "--long" option name and every subcommand name of `app`, recursively.
inline void CollectCliNames(const CLI::App& app, std::vector<std::string>* options,
                            std::vector<std::string>* commands) {
  for (const CLI::Option* option : app.get_options()) {
    for (const std::string& name : option->get_lnames()) options->push_back("--" + name);
  }
  for (const CLI::App* sub : app.get_subcommands([](const CLI::App*) { return true; })) {
    if (!sub->get_name().empty()) commands->push_back(sub->get_name());
    CollectCliNames(*sub, options, commands);
  }
}

// The unexpected arguments listed in a CLI11 error message.
inline std::vector<std::string> UnexpectedWords(const std::string& message) {
  const std::string marker = "not expected: ";
  const std::size_t at = message.find(marker);
  std::vector<std::string> words;
  if (at == std::string::npos) return words;
  std::size_t begin = at + marker.size();
  while (begin < message.size()) {
    std::size_t end = message.find(' ', begin);
    if (end == std::string::npos) end = message.size();
    if (end > begin) words.push_back(message.substr(begin, end - begin));
    begin = end + 1;
  }
  return words;
}

// "did you mean ...?" lines for unexpected arguments: the closest option
// (for "--x" or "--x=v") or command name of `app`.
inline std::string CliSuggestions(const CLI::App& app, const std::vector<std::string>& words) {
  std::vector<std::string> options, commands;
  CollectCliNames(app, &options, &commands);
  std::string text;
  for (std::string word : words) {
    const bool is_option = word.rfind("--", 0) == 0;
    if (is_option) word = word.substr(0, word.find('='));
    const std::vector<std::string>& names = is_option ? options : commands;
    std::string best;
    // Options: up to a third of the name wrong (at least 2 letters);
    // commands: up to a quarter (at least 1).
    std::size_t best_distance = (is_option ? std::max<std::size_t>(2, word.size() / 3)
                                           : std::max<std::size_t>(1, word.size() / 4)) +
                                1;
    for (const std::string& name : names) {
      const std::size_t distance = EditDistance(word, name);
      if (distance < best_distance) best = name, best_distance = distance;
    }
    if (!best.empty()) text += "did you mean '" + best + "' (not '" + word + "')?\n";
  }
  return text;
}

// Prints a usage error of `app` on stderr: the message, suggestions for the
// unexpected arguments (by default those the message lists), the usage
// synopsis and where to find more. Returns 2, the usage exit status.
inline int CliUsageError(const CLI::App& app, const std::string& message,
                         std::vector<std::string> unexpected = {}) {
  if (unexpected.empty()) unexpected = UnexpectedWords(message);
  const auto formatter = std::dynamic_pointer_cast<CLI::Formatter>(app.get_formatter());
  std::cerr << app.get_name() << ": " << message << "\n" << CliSuggestions(app, unexpected);
  if (formatter) std::cerr << formatter->make_usage(&app, app.get_name());
  std::cerr << "Run '" << app.get_name() << " --help' for more information.\n";
  return 2;
}

// Parses the command line. Returns -1 to go on, 0 after --help or --version
// (printed on stdout), 2 after a usage error (reported on stderr).
inline int ParseCli(CLI::App& app, std::vector<std::string> reversed_args) {
  try {
    app.parse(reversed_args);
    return -1;
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == static_cast<int>(CLI::ExitCodes::Success)) {
      app.exit(e);
      return 0;
    }
    // A word where a command was expected: name it rather than CLI11's "A
    // subcommand is required".
    const bool has_commands = !app.get_subcommands([](const CLI::App*) { return true; }).empty();
    if (has_commands && app.get_subcommands().empty()) {
      for (const std::string& word : app.remaining()) {
        if (word.empty() || word[0] == '-') continue;
        return CliUsageError(app, "unknown command '" + word + "'", {word});
      }
    }
    return CliUsageError(app, e.what());
  }
}

inline int ParseCli(CLI::App& app, int argc, char** argv, int first = 1) {
  std::vector<std::string> reversed(argv + first, argv + argc);
  std::reverse(reversed.begin(), reversed.end());
  return ParseCli(app, std::move(reversed));
}

// A transform for integer options: decimal digits only (no octal or hex
// reading of "010" or "0x10"), no sign for unsigned values, and a value that
// fits 64 bits (narrower types are range-checked by CLI11 itself).
inline CLI::Validator DecimalInteger(bool is_unsigned) {
  return CLI::Validator(
      [is_unsigned](std::string& text) -> std::string {
        std::size_t digits = text.size() > 1 && text[0] == '-' ? 1 : 0;
        if (digits == 1 && is_unsigned) return "must not be negative, got '" + text + "'";
        if (text.size() == digits ||
            text.find_first_not_of("0123456789", digits) != std::string::npos) {
          return "expects a decimal integer, got '" + text + "'";
        }
        const std::size_t nonzero = text.find_first_not_of('0', digits);
        text = text.substr(0, digits) +
               (nonzero == std::string::npos ? std::string("0") : text.substr(nonzero));
        if (is_unsigned) {
          std::uint64_t value = 0;
          const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
          if (error != std::errc() || end != text.data() + text.size()) {
            return "'" + text + "' does not fit 64 bits";
          }
        } else {
          std::int64_t value = 0;
          const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
          if (error != std::errc() || end != text.data() + text.size()) {
            return "'" + text + "' does not fit 64 bits";
          }
        }
        return {};
      },
      "", "DECIMAL");
}

// An option holding a number in [min, max] (integers: decimal, see
// DecimalInteger), its default shown in the help.
template <typename T>
CLI::Option* AddNumber(CLI::App& app, const std::string& name, T& value,
                       const std::string& description, T min, T max) {
  CLI::Option* option = app.add_option(name, value, description)->capture_default_str();
  if constexpr (std::is_integral_v<T>) option->transform(DecimalInteger(std::is_unsigned_v<T>));
  option->check(CLI::Range(min, max));
  return option;
}

// An option holding a finite real number accepted by `check` (for instance
// CLI::PositiveNumber), its default shown in the help.
template <typename T>
CLI::Option* AddReal(CLI::App& app, const std::string& name, T& value,
                     const std::string& description, const CLI::Validator& check = CLI::Number) {
  CLI::Option* option = app.add_option(name, value, description)->capture_default_str();
  option->check(CLI::Validator(
      [](std::string& text) -> std::string {
        double parsed = 0;
        if (!CLI::detail::lexical_cast(text, parsed) || !std::isfinite(parsed)) {
          return "expects a finite number, got '" + text + "'";
        }
        return {};
      },
      "", "FINITE"));
  if (&check != &CLI::Number) option->check(check);
  return option;
}

// Why `path` cannot be written (its folder missing, not a folder, or not
// writable; `path` itself a folder), or "" when it can be.
inline std::string OutputPathProblem(const std::string& path) {
  namespace fs = std::filesystem;
  if (path.empty()) return "empty output path";
  std::error_code error;
  if (fs::is_directory(path, error)) return path + " is a folder";
  fs::path folder = fs::path(path).parent_path();
  if (folder.empty()) folder = ".";
  if (!fs::exists(folder, error))
    return "cannot write " + path + ": folder " + folder.string() + " does not exist";
  if (!fs::is_directory(folder, error))
    return "cannot write " + path + ": " + folder.string() + " is not a folder";
  if (::access(folder.c_str(), W_OK) != 0)
    return "cannot write " + path + ": folder " + folder.string() + " is not writable";
  return {};
}

// Why the folder `path` cannot be created or written into, or "".
inline std::string OutputFolderProblem(const std::string& path) {
  namespace fs = std::filesystem;
  std::error_code error;
  fs::path existing = path.empty() ? fs::path(".") : fs::path(path);
  while (!existing.empty() && !fs::exists(existing, error)) existing = existing.parent_path();
  if (existing.empty()) existing = ".";
  if (!fs::is_directory(existing, error))
    return "cannot create " + path + ": " + existing.string() + " is not a folder";
  if (::access(existing.c_str(), W_OK) != 0)
    return "cannot write into " + path + ": " + existing.string() + " is not writable";
  return {};
}

// A CLI11 check of an output file path (see OutputPathProblem).
inline CLI::Validator WritableFile() {
  return CLI::Validator([](std::string& path) { return OutputPathProblem(path); }, "FILE",
                        "WRITABLE");
}

// Throws Error (kNotFound or kIo) unless `path` is a readable file.
inline void CheckInputFile(const std::string& path) {
  std::error_code error;
  if (!std::filesystem::exists(path, error))
    throw Error(ErrorCode::kNotFound, path + ": no such file");
  if (std::filesystem::is_directory(path, error))
    throw Error(ErrorCode::kIo, path + ": is a folder, not a file");
  if (::access(path.c_str(), R_OK) != 0) throw Error(ErrorCode::kIo, path + ": not readable");
}

}  // namespace hbrb::cli
