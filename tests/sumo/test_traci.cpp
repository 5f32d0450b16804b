// The TraCI port (issue 17, item 5): racer picks a free port and starts sumo on it, so another
// program can take the port first; racer must then retry on a new port and never talk to anything
// but the sumo it started.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>

#include "common/error.h"
#include "sim/process.h"
#include "sim/session.h"
#include "study/study.h"
#include "sumo_test_util.h"

namespace racer::sumo {
namespace {

using test::ScratchDir;

// A listening socket on 127.0.0.1 (port chosen by the kernel).
int listen_on_loopback(int& port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  const int one = 1;
  ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));  // as sumo's own server socket
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(addr);
  EXPECT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)), 0);
  EXPECT_EQ(::listen(fd, 8), 0);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  port = ntohs(addr.sin_port);
  return fd;
}

int connect_to_loopback(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = htons(static_cast<uint16_t>(port));
  EXPECT_EQ(::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)), 0);
  return fd;
}

// Another program holding a port: it accepts every connection and hangs up at once, so a client
// that mistakes it for sumo fails within milliseconds (rather than waiting for a TraCI answer).
class ForeignListener {
 public:
  ForeignListener() : fd_(listen_on_loopback(port_)) {
    thread_ = std::thread([this] {
      while (!stop_) {
        pollfd p{fd_, POLLIN, 0};
        if (::poll(&p, 1, 20) <= 0) continue;
        const int client = ::accept(fd_, nullptr, nullptr);
        if (client < 0) continue;
        ++accepted_;
        ::close(client);
      }
    });
  }
  ~ForeignListener() {
    stop_ = true;
    thread_.join();
    ::close(fd_);
  }
  int port() const { return port_; }
  int accepted() const { return accepted_; }

 private:
  int port_ = -1;
  int fd_;
  std::atomic<bool> stop_{false};
  std::atomic<int> accepted_{0};
  std::thread thread_;
};

// Two OVRV followers behind a speed dip, over libtraci.
PlatoonOptions traci_platoon(const std::filesystem::path& dir) {
  return test::short_platoon(dir, 2, Disturbance::kDip, BackendKind::kLibtraci);
}

TEST(TraciPeer, ListeningAndConnectionOwnersComeFromTheProcessesOwnSockets) {
  int port = -1;
  const int server = listen_on_loopback(port);
  ScratchDir dir;
  ChildProcess other({"/bin/sleep", "30"}, dir.path() / "sleep.log");
  EXPECT_TRUE(process_listens_on(::getpid(), port));
  EXPECT_FALSE(process_listens_on(other.pid(), port));  // someone listens there, but not this process
  EXPECT_FALSE(process_listens_on(::getpid(), port == 65535 ? 1 : port + 1));

  EXPECT_FALSE(connected_to_process(::getpid(), port));  // no connection yet
  const int client = connect_to_loopback(port);
  // The kernel has completed the handshake, but until accept() no process holds the far end.
  EXPECT_FALSE(connected_to_process(::getpid(), port));
  const int accepted = ::accept(server, nullptr, nullptr);
  ASSERT_GE(accepted, 0);
  EXPECT_TRUE(connected_to_process(::getpid(), port));
  EXPECT_FALSE(connected_to_process(other.pid(), port));
  ::close(accepted);
  ::close(client);
  ::close(server);
}

// Regression: racer used to accept any listener on the chosen port as sumo. With another program
// on the port, it connected to that program (here: a hang-up; in general a hang or a stranger's
// answers). Now sumo's failed bind is retried on a new port and racer talks only to its own sumo.
TEST(TraciPort, APortTakenByAnotherProgramIsRetriedAndTheStrangerNeverContacted) {
  ScratchDir dir;
  ForeignListener stranger;
  int chosen = 0;
  PlatoonOptions o = traci_platoon(dir.path());
  o.common.session.choose_traci_port = [&] { return ++chosen == 1 ? stranger.port() : free_tcp_port(); };
  auto model = test::ovrv_through_file(dir.path());
  const StudyResult r = run_platoon(model.get(), o);
  EXPECT_EQ(chosen, 2);  // the taken port, then a free one
  EXPECT_EQ(stranger.accepted(), 0);
  EXPECT_EQ(r.steps, 600u);
  EXPECT_EQ(r.metrics["collisions"], 0);
  EXPECT_EQ(test::child_processes(), 0);
}

TEST(TraciPort, EveryPortTakenIsAClearErrorAfterAFewAttempts) {
  ScratchDir dir;
  ForeignListener stranger;
  int chosen = 0;
  PlatoonOptions o = traci_platoon(dir.path());
  o.common.session.choose_traci_port = [&] {
    ++chosen;
    return stranger.port();
  };
  try {
    run_platoon(nullptr, o);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("another program took each of the 5 TCP ports"), std::string::npos) << e.what();
  }
  EXPECT_EQ(chosen, kTraciPortAttempts);
  EXPECT_EQ(stranger.accepted(), 0);
  EXPECT_EQ(test::child_processes(), 0);
}

// The sumo racer started may be a wrapper's child (a --sumo-binary script that does not exec):
// its sockets count as those of the process racer started.
TEST(TraciPort, ASumoStartedByAWrapperScriptIsRecognisedAsOurs) {
  ScratchDir dir;
  const auto sumo = find_executable("sumo");
  ASSERT_TRUE(sumo);
  const auto wrapper = dir.path() / "my-sumo";
  std::ofstream(wrapper) << "#!/bin/sh\n" << sumo->string() << " \"$@\"\n";
  std::filesystem::permissions(wrapper, std::filesystem::perms::owner_all);
  PlatoonOptions o = traci_platoon(dir.path());
  o.common.session.sumo_binary = wrapper.string();
  const StudyResult r = run_platoon(nullptr, o);
  EXPECT_EQ(r.steps, 600u);
  EXPECT_EQ(test::child_processes(), 0);
}

}  // namespace
}  // namespace racer::sumo
