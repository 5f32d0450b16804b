#pragma once
// Output files are written to a temporary sibling, flushed to disk (fsync) and renamed into place,
// so a reader never sees a half-written file and neither an interrupted run nor a power cut leaves
// a truncated one. Existing outputs are only replaced when the caller says so (the CLI's --force);
// without it the move into place itself refuses an existing file (renameat2 RENAME_NOREPLACE, or
// link + unlink where the filesystem lacks it), so a file that appears while we write, e.g. from a
// second run with the same --out, is never replaced either.
#include <filesystem>
#include <string>

namespace racer {

enum class Overwrite { kNo, kYes };

// Throws InputError if `path` exists and overwrite is kNo (also when it appears during the
// write), or if the file cannot be written.
void write_file_atomically(const std::filesystem::path& path, const std::string& contents,
                           Overwrite overwrite);

// Throws InputError naming the file if it exists and overwrite is kNo (call before long work).
void check_can_write(const std::filesystem::path& path, Overwrite overwrite);

// Whole file as a string; InputError if it cannot be read.
std::string read_file(const std::filesystem::path& path);

// For tests only. before_commit is called with the destination after the temporary is written and
// synced, just before it is moved into place, so a test can create the destination in exactly the
// window a concurrent writer would; without_rename_noreplace takes the link + unlink path that
// filesystems without RENAME_NOREPLACE get.
struct AtomicWriteTestHooks {
  void (*before_commit)(const std::filesystem::path& destination) = nullptr;
  bool without_rename_noreplace = false;
};
void set_atomic_write_hooks_for_tests(const AtomicWriteTestHooks& hooks);

}  // namespace racer
