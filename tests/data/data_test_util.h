#pragma once
// Helpers shared by the data tests: fixture access and an assertion on InputError's location.
#include <gtest/gtest.h>

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "common/atomic_file.h"
#include "common/error.h"

namespace racer::test {

inline std::filesystem::path fixture(const std::string& name) {
  return std::filesystem::path(RACER_TEST_FIXTURES) / "data" / name;
}

inline std::vector<std::string> split_lines(const std::string& text) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : text) {
    if (c == '\n') {
      out.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  if (!cur.empty()) out.push_back(cur);
  return out;
}

inline std::string join_lines(const std::vector<std::string>& lines, const std::string& eol = "\n") {
  std::string out;
  for (const auto& l : lines) out += l + eol;
  return out;
}

// Runs fn, which must throw an InputError at `line` naming `field`, whose message contains `what`.
inline void expect_input_error(const std::function<void()>& fn, std::size_t line, const std::string& field,
                               const std::string& what) {
  try {
    fn();
    ADD_FAILURE() << "no InputError thrown (expected line " << line << ", field '" << field << "', '" << what
                  << "')";
  } catch (const InputError& e) {
    EXPECT_EQ(e.line(), line) << e.what();
    EXPECT_EQ(e.field(), field) << e.what();
    EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << "message: " << e.what();
  }
}

}  // namespace racer::test
