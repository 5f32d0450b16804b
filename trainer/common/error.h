#pragma once
// One error type for everything a user can get wrong: a file, a line, a field and what is wrong.
// The CLI prints what() and exits non-zero; library code never prints or exits by itself.
#include <stdexcept>
#include <string>

namespace racer {

class InputError : public std::runtime_error {
 public:
  // line is 1-based; 0 means "the whole file". field may be empty.
  InputError(std::string file, std::size_t line, std::string field, const std::string& message);
  explicit InputError(const std::string& message);  // no file context (e.g. a bad CLI value)

  const std::string& file() const { return file_; }
  std::size_t line() const { return line_; }
  const std::string& field() const { return field_; }

 private:
  std::string file_;
  std::size_t line_ = 0;
  std::string field_;
};

}  // namespace racer
