#include "common/atomic_file.h"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>
#include <unistd.h>

#include "common/error.h"

namespace racer {

void check_can_write(const std::filesystem::path& path, Overwrite overwrite) {
  if (overwrite == Overwrite::kNo && std::filesystem::exists(path)) {
    throw InputError(path.string(), 0, "", "output exists; pass --force to overwrite it");
  }
}

void write_file_atomically(const std::filesystem::path& path, const std::string& contents,
                           Overwrite overwrite) {
  check_can_write(path, overwrite);
  const auto parent = path.has_parent_path() ? path.parent_path() : std::filesystem::path(".");
  std::error_code ec;
  std::filesystem::create_directories(parent, ec);
  if (ec) throw InputError(parent.string(), 0, "", "cannot create directory: " + ec.message());
  // The pid keeps two concurrent writers of the same output from sharing a temporary.
  const auto tmp = parent / ("." + path.filename().string() + ".tmp." + std::to_string(::getpid()));
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw InputError(tmp.string(), 0, "", std::string("cannot open for writing: ") + std::strerror(errno));
    out.write(contents.data(), static_cast<std::streamsize>(contents.size()));
    out.flush();
    if (!out) {
      std::filesystem::remove(tmp, ec);
      throw InputError(tmp.string(), 0, "", "write failed (disk full?)");
    }
  }
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::filesystem::remove(tmp, ec);
    throw InputError(path.string(), 0, "", "cannot move the finished file into place: " + ec.message());
  }
}

std::string read_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path.string(), 0, "", std::string("cannot open: ") + std::strerror(errno));
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace racer
