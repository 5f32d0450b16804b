#pragma once
// Runs an executable of ours (racer-train, racer-sumo) as a user would, for the tests that check
// exit codes and what it prints. stdout and stderr go through files in a scratch folder, so a
// chatty program cannot deadlock on a full pipe.
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

namespace racer::test {

struct ProgramOutcome {
  int exit_code = -1;  // 128 + signal if it was killed
  std::string out, err;
};

inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// Starts `program` with `args` and returns its pid without waiting (for tests that signal it or
// run several at once). Its stdout goes to `out` and its stderr to `err` (one file for both when
// they are the same path; "/dev/null" drops them).
inline pid_t start_program(const std::string& program, const std::vector<std::string>& args,
                           const std::filesystem::path& out, const std::filesystem::path& err) {
  const pid_t pid = fork();
  if (pid == 0) {
    const int fo = open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int fe = err == out ? fo : open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(fo, STDOUT_FILENO);
    dup2(fe, STDERR_FILENO);
    std::vector<char*> argv{const_cast<char*>(program.c_str())};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(program.c_str(), argv.data());
    _exit(127);
  }
  return pid;
}

inline ProgramOutcome run_program(const std::string& program, const std::vector<std::string>& args,
                                  const std::filesystem::path& scratch) {
  const std::filesystem::path out = scratch / "stdout.txt", err = scratch / "stderr.txt";
  const pid_t pid = start_program(program, args, out, err);
  int status = 0;
  waitpid(pid, &status, 0);
  ProgramOutcome o;
  o.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  o.out = slurp(out);
  o.err = slurp(err);
  return o;
}

}  // namespace racer::test
