#include "sim/process.h"

#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <deque>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include "common/error.h"

extern char** environ;

namespace racer::sumo {

void ensure_sumo_home() {
  const char* home = std::getenv("SUMO_HOME");
  if (home == nullptr || *home == '\0') ::setenv("SUMO_HOME", "/usr/share/sumo", 1);
}

std::optional<std::filesystem::path> find_executable(const std::string& name) {
  if (name.empty()) return std::nullopt;
  auto runnable = [](const std::filesystem::path& p) {
    std::error_code ec;
    return std::filesystem::is_regular_file(p, ec) && ::access(p.c_str(), X_OK) == 0;
  };
  if (name.find('/') != std::string::npos) {
    if (runnable(name)) return std::filesystem::absolute(name);
    return std::nullopt;
  }
  const char* path_env = std::getenv("PATH");
  std::stringstream dirs(path_env ? path_env : "/usr/local/bin:/usr/bin:/bin");
  std::string dir;
  while (std::getline(dirs, dir, ':')) {
    if (dir.empty()) continue;
    const std::filesystem::path candidate = std::filesystem::path(dir) / name;
    if (runnable(candidate)) return candidate;
  }
  return std::nullopt;
}

std::filesystem::path require_executable(const std::string& name, const std::string& what) {
  auto found = find_executable(name);
  if (!found) {
    throw InputError(what + " '" + name +
                     "' was not found (searched PATH); install Debian's sumo package or pass its path");
  }
  return *found;
}

std::string tail_of_file(const std::filesystem::path& path, int max_lines) {
  std::ifstream in(path);
  if (!in) return "";
  std::deque<std::string> lines;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    lines.push_back(line);
    if (static_cast<int>(lines.size()) > max_lines) lines.pop_front();
  }
  std::string out;
  for (const auto& l : lines) out += (out.empty() ? "" : "\n") + l;
  return out;
}

ChildProcess::ChildProcess(const std::vector<std::string>& argv, const std::filesystem::path& log_file) {
  ensure_sumo_home();  // every child here is a SUMO tool
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, log_file.c_str(), O_WRONLY | O_CREAT | O_APPEND,
                                   0644);
  posix_spawn_file_actions_adddup2(&actions, STDOUT_FILENO, STDERR_FILENO);
  posix_spawn_file_actions_addopen(&actions, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  // Nothing else of ours: an inherited socket would keep a port of ours open after we close it, and
  // make the child look like the owner of a port it never opened (see process_listens_on).
  posix_spawn_file_actions_addclosefrom_np(&actions, STDERR_FILENO + 1);
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, args[0], &actions, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (rc != 0) throw InputError("cannot start '" + argv[0] + "': " + std::strerror(rc));
  pid_ = pid;
}

ChildProcess::ChildProcess(ChildProcess&& other) noexcept : pid_(other.pid_), status_(other.status_) {
  other.pid_ = -1;
}

ChildProcess& ChildProcess::operator=(ChildProcess&& other) noexcept {
  if (this != &other) {
    terminate();
    pid_ = other.pid_;
    status_ = other.status_;
    other.pid_ = -1;
  }
  return *this;
}

ChildProcess::~ChildProcess() { terminate(); }

bool ChildProcess::alive() {
  if (pid_ < 0 || status_) return false;
  int status = 0;
  const pid_t r = ::waitpid(pid_, &status, WNOHANG);
  if (r == pid_) {
    status_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + (WIFSIGNALED(status) ? WTERMSIG(status) : 0);
    return false;
  }
  return r == 0;
}

std::optional<int> ChildProcess::exit_status() {
  alive();
  return status_;
}

std::optional<int> ChildProcess::wait_for(std::chrono::milliseconds timeout) {
  const auto deadline = timeout == kForever ? std::chrono::steady_clock::time_point::max()
                                            : std::chrono::steady_clock::now() + timeout;
  while (alive()) {
    if (std::chrono::steady_clock::now() >= deadline) return std::nullopt;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return status_;
}

void ChildProcess::terminate() noexcept {
  if (pid_ < 0) return;
  if (alive()) {
    ::kill(pid_, SIGTERM);
    if (!wait_for(std::chrono::milliseconds(2000))) {
      ::kill(pid_, SIGKILL);
      int status = 0;
      ::waitpid(pid_, &status, 0);
      status_ = 137;
    }
  }
  pid_ = -1;
}

void run_tool(const std::vector<std::string>& argv, const std::filesystem::path& log_file,
              std::chrono::milliseconds timeout, const std::string& what) {
  std::vector<std::string> resolved = argv;
  resolved[0] = require_executable(argv[0], what).string();
  ChildProcess child(resolved, log_file);
  const auto status = child.wait_for(timeout);
  if (!status) {
    child.terminate();
    throw InputError(what + " '" + argv[0] + "' did not finish within " + std::to_string(timeout.count()) +
                     " ms; log " + log_file.string() + ":\n" + tail_of_file(log_file));
  }
  if (*status != 0) {
    throw InputError(what + " '" + argv[0] + "' failed (exit status " + std::to_string(*status) + "):\n" +
                     tail_of_file(log_file));
  }
}

int free_tcp_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) throw InputError("cannot open a socket to find a free port");
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof(addr);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
    ::close(fd);
    throw InputError("cannot find a free TCP port");
  }
  const int port = ntohs(addr.sin_port);
  ::close(fd);
  return port;
}

namespace {

// One row of /proc/net/tcp or tcp6: addresses as the kernel prints them (hex), ports decoded.
struct TcpSocket {
  std::string local_address, remote_address;
  int local_port = -1, remote_port = -1;
  std::string state;  // "0A" listening, "01" established
  std::string inode;
};

std::vector<TcpSocket> tcp_sockets() {
  std::vector<TcpSocket> out;
  for (const char* table : {"/proc/net/tcp", "/proc/net/tcp6"}) {
    std::ifstream in(table);
    std::string line;
    std::getline(in, line);  // header
    while (std::getline(in, line)) {
      // sl local_address rem_address st tx_queue:rx_queue tr:tm->when retrnsmt uid timeout inode
      std::istringstream fields(line);
      std::string slot, local, remote, state, queues, timer, retransmits, uid, timeout, inode;
      fields >> slot >> local >> remote >> state >> queues >> timer >> retransmits >> uid >> timeout >> inode;
      const auto lc = local.rfind(':'), rc = remote.rfind(':');
      if (!fields || lc == std::string::npos || rc == std::string::npos) continue;
      out.push_back({local.substr(0, lc), remote.substr(0, rc), std::stoi(local.substr(lc + 1), nullptr, 16),
                     std::stoi(remote.substr(rc + 1), nullptr, 16), state, inode});
    }
  }
  return out;
}

// The inodes of the sockets process `pid` holds ("self" for this one): /proc/<pid>/fd/N -> socket:[inode].
void add_socket_inodes(const std::string& pid, std::set<std::string>& out) {
  std::error_code ec;
  for (const auto& fd : std::filesystem::directory_iterator("/proc/" + pid + "/fd", ec)) {
    const std::string target = std::filesystem::read_symlink(fd.path(), ec).string();
    if (!ec && target.rfind("socket:[", 0) == 0) out.insert(target.substr(8, target.size() - 9));
  }
}

// Those of `pid` and of its descendants: a --sumo-binary that is a wrapper script may run sumo as
// its child instead of exec'ing it.
std::set<std::string> socket_inodes_of_tree(int pid) {
  std::map<std::string, std::vector<std::string>> children;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator("/proc", ec)) {
    const std::string name = e.path().filename();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::ifstream in(e.path() / "stat");
    std::string line;
    std::getline(in, line);
    const auto close_paren = line.rfind(')');  // the command name may hold spaces and parentheses
    if (close_paren == std::string::npos) continue;
    std::istringstream rest(line.substr(close_paren + 1));
    std::string state, ppid;
    if (rest >> state >> ppid) children[ppid].push_back(name);
  }
  std::set<std::string> out;
  std::vector<std::string> todo{std::to_string(pid)};
  while (!todo.empty()) {
    const std::string p = todo.back();
    todo.pop_back();
    add_socket_inodes(p, out);
    for (const auto& c : children[p]) todo.push_back(c);
  }
  return out;
}

}  // namespace

bool process_listens_on(int pid, int port) {
  const auto theirs = socket_inodes_of_tree(pid);
  for (const auto& s : tcp_sockets()) {
    if (s.state == "0A" && s.local_port == port && theirs.count(s.inode)) return true;
  }
  return false;
}

bool connected_to_process(int pid, int port) {
  const auto sockets = tcp_sockets();
  std::set<std::string> ours;
  add_socket_inodes("self", ours);
  const auto theirs = socket_inodes_of_tree(pid);
  for (const auto& mine : sockets) {
    if (mine.state != "01" || mine.remote_port != port || !ours.count(mine.inode)) continue;
    for (const auto& peer : sockets) {
      if (peer.state == "01" && theirs.count(peer.inode) && peer.local_port == port &&
          peer.remote_port == mine.local_port && peer.local_address == mine.remote_address &&
          peer.remote_address == mine.local_address) {
        return true;
      }
    }
  }
  return false;
}

TraciServer start_traci_server(const std::vector<std::string>& argv, const std::filesystem::path& log_file,
                               const std::function<int()>& choose_port, std::chrono::milliseconds timeout) {
  // We pick the port (sumo cannot be asked to choose one and say which), so between our check and
  // sumo's bind another program can take it, and a program listening there answers a connect as
  // well as sumo would. Hence: a port sumo could not bind is retried with another, and we wait
  // until the socket listening on the port is sumo's own (an fd in /proc/<pid>/fd of sumo or of a
  // process it started), never merely "someone listens". The kernel admits one listener per port (sumo does not set SO_REUSEPORT),
  // so a connect to 127.0.0.1:port then reaches sumo; the backend checks the connection as well.
  for (int attempt = 1;; ++attempt) {
    const int port = choose_port();
    std::vector<std::string> args = argv;
    args.insert(args.end(), {"--remote-port", std::to_string(port)});
    std::error_code ec;
    std::filesystem::remove(log_file, ec);  // this attempt's messages only
    TraciServer server{ChildProcess(args, log_file), port};
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    bool port_taken = false;
    while (!process_listens_on(server.process.pid(), port)) {
      if (!server.process.alive()) {
        const std::string log = tail_of_file(log_file);
        // SUMO's own text (foreign/tcpip/socket.cpp), untranslated; the errno text after it may be.
        port_taken = log.find("Unable to create listening socket") != std::string::npos;
        if (port_taken && attempt < kTraciPortAttempts) break;
        throw InputError((port_taken ? "another program took each of the " + std::to_string(attempt) +
                                           " TCP ports racer chose before sumo could listen there"
                                     : "sumo exited while loading the scenario") +
                         " (status " + std::to_string(server.process.exit_status().value_or(-1)) + "):\n" + log);
      }
      if (std::chrono::steady_clock::now() > deadline) {
        server.process.terminate();
        throw InputError("sumo did not open its TraCI port " + std::to_string(port) + " within " +
                         std::to_string(timeout.count() / 1000) + " s; log:\n" + tail_of_file(log_file));
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    if (!port_taken) return server;
  }
}

}  // namespace racer::sumo
