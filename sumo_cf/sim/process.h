#pragma once
// Child processes (netconvert, and sumo when driven over libtraci) started and reaped by us, so a
// failure gives SUMO's own message within seconds and no process outlives its owner.
#include <chrono>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace racer::sumo {

// Makes sure SUMO_HOME is set (to /usr/share/sumo, Debian's location, when absent): without it sumo
// rejects XML files that carry schema references and netconvert looks the schemas up on the web.
void ensure_sumo_home();

// The absolute path of `name` (searched on PATH unless it contains a '/'), or nullopt.
std::optional<std::filesystem::path> find_executable(const std::string& name);

// Same, but throws InputError("... not found ...") naming what it is for (e.g. "the sumo binary").
std::filesystem::path require_executable(const std::string& name, const std::string& what);

// The last `max_lines` lines of a text file ("" if unreadable); for error messages.
std::string tail_of_file(const std::filesystem::path& path, int max_lines = 15);

class ChildProcess {
 public:
  ChildProcess() = default;
  // Starts argv[0] (already resolved) with stdout+stderr appended to log_file.
  ChildProcess(const std::vector<std::string>& argv, const std::filesystem::path& log_file);
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;
  ChildProcess(ChildProcess&& other) noexcept;
  ChildProcess& operator=(ChildProcess&& other) noexcept;
  ~ChildProcess();  // terminates (SIGTERM, then SIGKILL after 2 s) and reaps

  int pid() const { return pid_; }
  bool alive();                     // false once it exited (reaps it)
  std::optional<int> exit_status();  // set once it exited
  // Waits up to `timeout`; returns the exit status or nullopt on timeout.
  std::optional<int> wait_for(std::chrono::milliseconds timeout);
  void terminate() noexcept;

 private:
  int pid_ = -1;
  std::optional<int> status_;
};

// Runs a tool to completion (e.g. netconvert). Throws InputError with the tool's log tail if it is
// missing, fails, or takes longer than `timeout`.
void run_tool(const std::vector<std::string>& argv, const std::filesystem::path& log_file,
              std::chrono::milliseconds timeout, const std::string& what);

// A TCP port that was free a moment ago (the kernel's choice for port 0).
int free_tcp_port();

// True once some process listens on 127.0.0.1/0.0.0.0:port (read from /proc/net/tcp, which does not
// take the server's only client slot the way a probing connect would).
bool port_is_listening(int port);

}  // namespace racer::sumo
