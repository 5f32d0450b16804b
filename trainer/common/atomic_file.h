#pragma once
// Output files are written to a temporary sibling and renamed into place, so a reader never sees a
// half-written file and an interrupted run never leaves a truncated one. Existing outputs are only
// replaced when the caller says so (the CLI's --force).
#include <filesystem>
#include <string>

namespace racer {

enum class Overwrite { kNo, kYes };

// Throws InputError if `path` exists and overwrite is kNo, or if the file cannot be written.
void write_file_atomically(const std::filesystem::path& path, const std::string& contents,
                           Overwrite overwrite);

// Throws InputError naming the file if it exists and overwrite is kNo (call before long work).
void check_can_write(const std::filesystem::path& path, Overwrite overwrite);

// Whole file as a string; InputError if it cannot be read.
std::string read_file(const std::filesystem::path& path);

}  // namespace racer
