#pragma once
// Child processes (netconvert, and sumo when driven over libtraci) started and reaped by us, so a
// failure gives SUMO's own message within seconds and no process outlives its owner.
#include <chrono>
#include <filesystem>
#include <functional>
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
  // Waits up to `timeout` (kForever: as long as it takes); returns the exit status or nullopt on
  // timeout.
  static constexpr std::chrono::milliseconds kForever = std::chrono::milliseconds::max();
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

// A TCP port that was free a moment ago (the kernel's choice for port 0). Another program may take it
// before sumo binds it: start_traci_server retries.
int free_tcp_port();

// Who owns a TCP port, read from /proc/net/tcp{,6} and /proc/<pid>/fd (Linux). Neither connects:
// a probing connect would take a TraCI server's only client slot. "Process `pid`" includes the
// processes it started (a wrapper script's sumo).
// True while process `pid` holds a listening socket on `port` (any local address).
bool process_listens_on(int pid, int port);
// True if this process has an established connection to `port` whose other end is a socket held
// by process `pid`.
bool connected_to_process(int pid, int port);

// A sumo (or sumo-gui) started as a TraCI server, listening on `port`.
struct TraciServer {
  ChildProcess process;
  int port = -1;
};

// Starts argv (a resolved sumo binary and its arguments, without --remote-port) on a port from
// choose_port and returns once that very process listens there. A port taken by another program
// before sumo could bind it (sumo exits: "Unable to create listening socket") is retried with a new
// one, up to kTraciPortAttempts times. Throws InputError with sumo's log if it exits for any other
// reason, or does not listen within `timeout`.
inline constexpr int kTraciPortAttempts = 5;
TraciServer start_traci_server(const std::vector<std::string>& argv, const std::filesystem::path& log_file,
                               const std::function<int()>& choose_port, std::chrono::milliseconds timeout);

}  // namespace racer::sumo
