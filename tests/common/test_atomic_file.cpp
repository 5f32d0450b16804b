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

// Another writer (a second run with the same --out) creates the output after the existence check
// and before the finished file is moved into place: it must survive, and this write must fail
// with the collision named. A check-then-rename replaced it silently.
void create_destination(const std::filesystem::path& destination) {
  std::ofstream(destination, std::ios::binary) << "the other run's file";
}

// Resets the hooks however the test ends.
struct ScopedHooks {
  explicit ScopedHooks(const AtomicWriteTestHooks& h) { set_atomic_write_hooks_for_tests(h); }
  ~ScopedHooks() { set_atomic_write_hooks_for_tests({}); }
};

TEST(AtomicFile, NeverReplacesAFileThatAppearsDuringTheWrite) {
  // Both ways into place: renameat2 RENAME_NOREPLACE, and link + unlink where a filesystem lacks it.
  for (bool without_noreplace : {false, true}) {
    SCOPED_TRACE(without_noreplace ? "link + unlink" : "RENAME_NOREPLACE");
    const auto dir = temp_dir() / (without_noreplace ? "link" : "noreplace");
    std::filesystem::create_directories(dir);
    const auto path = dir / "out.json";
    {
      const ScopedHooks hooks({create_destination, without_noreplace});
      try {
        write_file_atomically(path, "ours", Overwrite::kNo);
        ADD_FAILURE() << "the file that appeared was replaced";
      } catch (const InputError& e) {
        EXPECT_EQ(e.file(), path.string());
        EXPECT_NE(std::string(e.what()).find("appeared while this run was writing it"), std::string::npos)
            << e.what();
      }
    }
    EXPECT_EQ(read_file(path), "the other run's file");
    // Nothing of ours is left behind: only the other run's file is in the folder.
    int files = 0;
    for (const auto& entry : std::filesystem::directory_iterator(dir)) {
      EXPECT_EQ(entry.path().filename(), "out.json");
      ++files;
    }
    EXPECT_EQ(files, 1);

    // Without a competitor the same path writes the file and removes the temporary's name.
    {
      const ScopedHooks hooks({nullptr, without_noreplace});
      write_file_atomically(dir / "fresh.json", "fresh", Overwrite::kNo);
    }
    EXPECT_EQ(read_file(dir / "fresh.json"), "fresh");
    files = 0;
    for (const auto& entry : std::filesystem::directory_iterator(dir)) files += entry.is_regular_file() ? 1 : 0;
    EXPECT_EQ(files, 2);
  }

  // With --force the same race ends with our file in place (replacing is what was asked for).
  const auto forced = temp_dir() / "forced.json";
  {
    const ScopedHooks hooks({create_destination, false});
    write_file_atomically(forced, "ours", Overwrite::kYes);
  }
  EXPECT_EQ(read_file(forced), "ours");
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
