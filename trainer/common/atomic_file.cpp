#include "common/atomic_file.h"

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>

#include <fcntl.h>
#include <unistd.h>

#include "common/error.h"

namespace racer {
namespace {

AtomicWriteTestHooks g_hooks;

std::string errno_text(int e) { return std::strerror(e); }

[[noreturn]] void exists_error(const std::filesystem::path& path, const char* detail = "") {
  throw InputError(path.string(), 0, "", std::string("output exists; pass --force to overwrite it") + detail);
}

// write(2) until everything is written (it may write less, or be interrupted by a signal).
bool write_all(int fd, const std::string& contents) {
  const char* p = contents.data();
  std::size_t left = contents.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0 && errno == EINTR) continue;
    if (n == 0) errno = EIO;
    if (n <= 0) return false;
    p += n;
    left -= static_cast<std::size_t>(n);
  }
  return true;
}

// Makes the rename itself durable: a directory entry reaches the disk with the directory's fsync.
// Filesystems that cannot sync a directory say EINVAL (nothing to do there); anything else is a
// failed write.
void sync_directory(const std::filesystem::path& dir, const std::filesystem::path& file) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;  // the rename succeeded, so the directory exists; a racing rmdir is not our file
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  if (rc != 0 && err != EINVAL && err != EROFS) {
    throw InputError(file.string(), 0, "", "written, but its folder could not be synced to disk: " + errno_text(err));
  }
}

// Moves tmp to path only if path does not exist, atomically: false if it exists. renameat2's
// RENAME_NOREPLACE does it in one step; filesystems without it (NFS, some FUSE) get link(), which
// fails with EEXIST just as atomically, and then the temporary's name is removed.
bool move_without_replacing(const std::filesystem::path& tmp, const std::filesystem::path& path) {
  if (!g_hooks.without_rename_noreplace) {
    if (::renameat2(AT_FDCWD, tmp.c_str(), AT_FDCWD, path.c_str(), RENAME_NOREPLACE) == 0) return true;
    if (errno == EEXIST) return false;
    if (errno != EINVAL && errno != ENOSYS && errno != EOPNOTSUPP) {
      throw InputError(path.string(), 0, "", "cannot move the finished file into place: " + errno_text(errno));
    }
  }
  if (::link(tmp.c_str(), path.c_str()) != 0) {
    if (errno == EEXIST) return false;
    throw InputError(path.string(), 0, "",
                     "cannot move the finished file into place without risking to replace another file "
                     "(the filesystem supports neither RENAME_NOREPLACE nor hard links): " +
                         errno_text(errno));
  }
  ::unlink(tmp.c_str());
  return true;
}

}  // namespace

void set_atomic_write_hooks_for_tests(const AtomicWriteTestHooks& hooks) { g_hooks = hooks; }

void check_can_write(const std::filesystem::path& path, Overwrite overwrite) {
  if (overwrite == Overwrite::kNo && std::filesystem::exists(path)) exists_error(path);
}

void write_file_atomically(const std::filesystem::path& path, const std::string& contents,
                           Overwrite overwrite) {
  // Fails early, before anything is written; the move into place below is what guarantees it.
  check_can_write(path, overwrite);
  const auto parent = path.has_parent_path() ? path.parent_path() : std::filesystem::path(".");
  std::error_code ec;
  std::filesystem::create_directories(parent, ec);
  if (ec) throw InputError(parent.string(), 0, "", "cannot create directory: " + ec.message());
  // pid and a per-process counter keep concurrent writers (processes or threads) of the same
  // output off each other's temporary; O_EXCL makes sure of it.
  static std::atomic<unsigned> counter{0};
  const auto tmp = parent / ("." + path.filename().string() + ".tmp." + std::to_string(::getpid()) + "." +
                             std::to_string(counter.fetch_add(1)));
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
  if (fd < 0) throw InputError(tmp.string(), 0, "", "cannot open for writing: " + errno_text(errno));
  // The data must be on disk before the rename makes it the file: otherwise a crash right after
  // could leave an empty file under the final name.
  int err = 0;
  if (!write_all(fd, contents)) {
    err = errno != 0 ? errno : EIO;
  } else if (::fsync(fd) != 0) {
    err = errno;
  }
  if (::close(fd) != 0 && err == 0) err = errno;
  if (err != 0) {
    ::unlink(tmp.c_str());
    throw InputError(tmp.string(), 0, "", "write failed: " + errno_text(err));
  }
  if (g_hooks.before_commit != nullptr) g_hooks.before_commit(path);
  if (overwrite == Overwrite::kYes) {
    if (::rename(tmp.c_str(), path.c_str()) != 0) {
      const int rename_err = errno;
      ::unlink(tmp.c_str());
      throw InputError(path.string(), 0, "", "cannot move the finished file into place: " + errno_text(rename_err));
    }
  } else {
    bool moved = false;
    try {
      moved = move_without_replacing(tmp, path);
    } catch (...) {
      ::unlink(tmp.c_str());
      throw;
    }
    if (!moved) {
      ::unlink(tmp.c_str());
      exists_error(path, " (it appeared while this run was writing it)");
    }
  }
  sync_directory(parent, path);
}

std::string read_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path.string(), 0, "", std::string("cannot open: ") + std::strerror(errno));
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace racer
