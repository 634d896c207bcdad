#include "core/text_io.h"

#include <fcntl.h>
#include <sys/syscall.h>
#include <unistd.h>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "core/error.h"

namespace lgtsim {

void RequireWritableTextPath(const std::string& path) {
  Require(!path.empty(), "empty output file name");
  const auto dir = std::filesystem::path(path).parent_path();
  Require(dir.empty() || std::filesystem::is_directory(dir),
          "cannot write '" + path + "': folder '" + dir.string() + "' does not exist");
}

void CommitWrittenFile(const std::filesystem::path& tmp, const std::string& path) {
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    throw Error("cannot write '" + path + "': " + ec.message());
  }
}

namespace {

// Slot states: 0 free, 1 being filled or emptied, 2 holds a file to unlink,
// 3 a folder to empty and remove.
constexpr int kTemporarySlots = 64;
constexpr size_t kTemporaryPathMax = 4096;
constexpr int kFileSlot = 2, kFolderSlot = 3;
std::atomic<int> g_slot_state[kTemporarySlots];
char g_slot_path[kTemporarySlots][kTemporaryPathMax];

// The files of a flat folder, with async-signal-safe calls only
// (std::filesystem and readdir may allocate or lock).
void UnlinkFolderFiles(const char* path) {
  const int fd = ::open(path, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd >= 0) {
    alignas(8) char buf[4096];
    for (long n; (n = ::syscall(SYS_getdents64, fd, buf, sizeof buf)) > 0;) {
      for (long at = 0; at < n;) {
        // struct linux_dirent64: d_ino (8), d_off (8), d_reclen (2), d_type (1), d_name
        unsigned short reclen;
        std::memcpy(&reclen, buf + at + 16, sizeof reclen);
        const char* name = buf + at + 19;
        if (std::strcmp(name, ".") != 0 && std::strcmp(name, "..") != 0) ::unlinkat(fd, name, 0);
        at += reclen;
      }
    }
    ::close(fd);
  }
}

// Its files, then the folder. The signal may be taken by one thread while
// another is writing a file into the folder (animate's next frame), so the
// folder is emptied again until rmdir succeeds: once it is gone, no file can
// be made in it.
void RemoveFlatFolder(const char* path) {
  const int saved = errno;
  for (int attempt = 0; attempt < 10000; ++attempt) {
    UnlinkFolderFiles(path);
    if (::rmdir(path) == 0 || (errno != ENOTEMPTY && errno != EEXIST)) break;
  }
  errno = saved;
}

extern "C" void UnlinkTemporariesAndReraise(int sig) {
  for (int i = 0; i < kTemporarySlots; ++i)
    if (g_slot_state[i].load(std::memory_order_acquire) == kFileSlot) ::unlink(g_slot_path[i]);
  for (int i = 0; i < kTemporarySlots; ++i)
    if (g_slot_state[i].load(std::memory_order_acquire) == kFolderSlot) RemoveFlatFolder(g_slot_path[i]);
  std::signal(sig, SIG_DFL);
  std::raise(sig);
}

// The slot now holding `tmp` (kFileSlot or kFolderSlot), or -1 when all are taken.
int RegisterTemporary(const std::filesystem::path& tmp, int kind) {
  const std::string path = std::filesystem::absolute(tmp).string();
  if (path.size() >= kTemporaryPathMax) return -1;
  for (int i = 0; i < kTemporarySlots; ++i) {
    int free = 0;
    if (!g_slot_state[i].compare_exchange_strong(free, 1, std::memory_order_acquire)) continue;
    std::memcpy(g_slot_path[i], path.c_str(), path.size() + 1);
    g_slot_state[i].store(kind, std::memory_order_release);
    return i;
  }
  return -1;
}

}  // namespace

RegisteredTemporary::RegisteredTemporary(const std::filesystem::path& tmp, TemporaryKind kind)
    : slot_(RegisterTemporary(tmp, kind == TemporaryKind::kFolder ? kFolderSlot : kFileSlot)) {}

RegisteredTemporary::RegisteredTemporary(RegisteredTemporary&& other) noexcept : slot_(other.slot_) {
  other.slot_ = -1;
}

RegisteredTemporary::~RegisteredTemporary() {
  if (slot_ >= 0) g_slot_state[slot_].store(0, std::memory_order_release);
}

void RemoveTemporariesOnSignal() {
  for (int sig : {SIGINT, SIGTERM, SIGHUP}) {
    struct sigaction old {};
    if (sigaction(sig, nullptr, &old) == 0 && old.sa_handler == SIG_IGN) continue;
    struct sigaction act {};
    act.sa_handler = &UnlinkTemporariesAndReraise;
    sigemptyset(&act.sa_mask);
    sigaction(sig, &act, nullptr);
  }
}

std::filesystem::path TemporaryPathFor(const std::string& target) {
  static std::atomic<unsigned> counter{0};  // threads of one process (batch) write side by side
  const std::filesystem::path t(target);
  return t.parent_path() / ("." + t.stem().string() + ".tmp" + std::to_string(::getpid()) + "_" +
                            std::to_string(counter++) + t.extension().string());
}

PendingFile::PendingFile(std::filesystem::path tmp, std::string target)
    : tmp_(std::move(tmp)), target_(std::move(target)), registered_(tmp_) {}
PendingFile::PendingFile(PendingFile&& o) noexcept
    : tmp_(std::move(o.tmp_)),
      target_(std::move(o.target_)),
      done_(o.done_),
      registered_(std::move(o.registered_)) {
  o.done_ = true;
}
PendingFile::~PendingFile() {
  if (!done_) std::remove(tmp_.c_str());
}
void PendingFile::Commit() {
  Require(!done_, "cannot write '" + target_ + "': committed twice");
  done_ = true;
  CommitWrittenFile(tmp_, target_);
}

PendingFile WriteTextPending(const std::string& path, const std::string& text) {
  RequireWritableTextPath(path);
  const std::filesystem::path tmp = TemporaryPathFor(path);
  const RegisteredTemporary registered(tmp);  // until the PendingFile below holds it
  {
    std::ofstream out(tmp, std::ios::binary);
    out << text;
    out.close();
    if (!out) {
      std::remove(tmp.c_str());
      throw Error("cannot write '" + path + "'");
    }
  }
  return PendingFile(tmp, path);
}

void WriteTextFile(const std::string& path, const std::string& text) {
  WriteTextPending(path, text).Commit();
}

std::string ReadTextFile(const std::string& path) {
  Require(std::filesystem::is_regular_file(path), "cannot read '" + path + "': no such file");
  std::ifstream in(path, std::ios::binary);
  Require(static_cast<bool>(in), "cannot read '" + path + "'");
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

nlohmann::json ReadJsonFile(const std::string& path) {
  const std::string text = ReadTextFile(path);
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    throw Error("cannot parse '" + path + "' as JSON: " + e.what());
  }
}

nlohmann::json JsonNumber(double v) {
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  Require(std::isfinite(v), "cannot write a NaN to JSON");
  return v;
}

double JsonToDouble(const nlohmann::json& j) {
  if (j.is_number()) return j.get<double>();
  if (j.is_string() && j.get<std::string>() == "inf") return std::numeric_limits<double>::infinity();
  if (j.is_string() && j.get<std::string>() == "-inf") return -std::numeric_limits<double>::infinity();
  throw Error("expected a number or \"inf\" in JSON, got " + j.dump());
}

}  // namespace lgtsim
