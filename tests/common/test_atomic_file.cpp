#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "common/atomic_file.h"
#include "common/error.h"

namespace racer {
namespace {

std::filesystem::path temp_dir() {
  auto dir = std::filesystem::temp_directory_path() / ("racer_test_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) +
                                                      "_" + ::testing::UnitTest::GetInstance()->current_test_info()->name());
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

TEST(AtomicFile, WritesAndReadsBack) {
  const auto path = temp_dir() / "out.txt";
  write_file_atomically(path, "hello\n", Overwrite::kNo);
  EXPECT_EQ(read_file(path), "hello\n");
}

TEST(AtomicFile, RefusesToOverwriteWithoutPermission) {
  const auto path = temp_dir() / "out.txt";
  write_file_atomically(path, "first", Overwrite::kNo);
  try {
    write_file_atomically(path, "second", Overwrite::kNo);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("--force"), std::string::npos) << e.what();
  }
  EXPECT_EQ(read_file(path), "first");
  write_file_atomically(path, "second", Overwrite::kYes);
  EXPECT_EQ(read_file(path), "second");
}

TEST(AtomicFile, LeavesNoTemporaryBehind) {
  const auto dir = temp_dir();
  write_file_atomically(dir / "a.json", "{}", Overwrite::kNo);
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    (void)entry;
    ++files;
  }
  EXPECT_EQ(files, 1);
}

TEST(AtomicFile, MissingFileIsAnInputErrorNamingIt) {
  try {
    (void)read_file("/nonexistent/racer/file.csv");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "/nonexistent/racer/file.csv");
  }
}

}  // namespace
}  // namespace racer
