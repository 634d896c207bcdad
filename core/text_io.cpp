#include "core/text_io.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <unistd.h>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <mutex>
#include <set>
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
    throw RunTimeError("cannot write '" + path + "': " + ec.message());
  }
  // The rename itself on disk: best effort (some file systems refuse a folder's fsync).
  const std::filesystem::path dir = std::filesystem::path(path).parent_path();
  const int fd = ::open(dir.empty() ? "." : dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
}

void WriteFileDurably(const std::filesystem::path& file, std::initializer_list<std::string_view> parts,
                      const std::string& target) {
  auto fail = [&](int fd, int err) {
    if (fd >= 0) ::close(fd);
    ::unlink(file.c_str());
    throw RunTimeError("cannot write '" + target + "': " + std::strerror(err));
  };
  const int fd = ::open(file.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
  if (fd < 0) fail(-1, errno);
  for (std::string_view part : parts) {
    while (!part.empty()) {  // write() may write less than asked: go on until all or an error
      const ssize_t n = ::write(fd, part.data(), part.size());
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) fail(fd, n < 0 ? errno : ENOSPC);
      part.remove_prefix(static_cast<size_t>(n));
    }
  }
  if (::fsync(fd) != 0) fail(fd, errno);
  if (::close(fd) != 0) fail(-1, errno);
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

namespace {
// The process id in a temporary's name (.STEM.tmpPID_N.EXT), or 0 when `name`
// is not one.
long TemporaryPid(const std::string& name) {
  if (name.size() < 2 || name[0] != '.') return 0;
  const size_t at = name.find(".tmp", 1);
  if (at == std::string::npos) return 0;
  size_t i = at + 4, digits = 0;
  long pid = 0;
  for (; i < name.size() && std::isdigit(static_cast<unsigned char>(name[i])) && digits < 10; ++i, ++digits)
    pid = pid * 10 + (name[i] - '0');
  if (digits == 0 || i >= name.size() || name[i] != '_') return 0;
  size_t n = ++i;
  while (i < name.size() && std::isdigit(static_cast<unsigned char>(name[i]))) ++i;
  if (i == n || (i < name.size() && name[i] != '.')) return 0;
  return pid;
}

// Removes, once per folder a process writes to, the temporaries of processes
// that no longer run (a live one, ours or another's, keeps its own).
void RemoveStaleTemporaries(const std::filesystem::path& dir) {
  static std::mutex mutex;
  static std::set<std::string> swept;
  std::error_code ec;
  const std::string key = std::filesystem::absolute(dir.empty() ? "." : dir, ec).string();
  {
    std::lock_guard lock(mutex);
    if (ec || !swept.insert(key).second) return;
  }
  for (std::filesystem::directory_iterator it(key, ec), end; !ec && it != end; it.increment(ec)) {
    const long pid = TemporaryPid(it->path().filename().string());
    if (pid <= 0 || pid == ::getpid()) continue;
    if (::kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH)
      continue;  // still running (EPERM: another user's)
    std::error_code ignored;
    if (it->is_regular_file(ignored))
      std::filesystem::remove(it->path(), ignored);
    else if (it->is_directory(ignored))  // animate's PNG frames folder
      std::filesystem::remove_all(it->path(), ignored);
  }
}
}  // namespace

std::filesystem::path TemporaryPathFor(const std::string& target) {
  static std::atomic<unsigned> counter{0};  // threads of one process (batch) write side by side
  const std::filesystem::path t(target);
  RemoveStaleTemporaries(t.parent_path());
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
  WriteFileDurably(tmp, {text}, path);        // removes tmp on failure
  return PendingFile(tmp, path);
}

void WriteTextFile(const std::string& path, const std::string& text) {
  WriteTextPending(path, text).Commit();
}

std::string ReadTextFile(const std::string& path, size_t max_bytes) {
  // O_NONBLOCK: opening a FIFO returns at once instead of waiting for a writer;
  // fstat then refuses it, on the very file opened.
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    const int err = errno;
    throw InputError("cannot read '" + path + "': " + (err == ENOENT ? "no such file" : std::strerror(err)));
  }
  struct stat st {};
  const bool regular = ::fstat(fd, &st) == 0 && S_ISREG(st.st_mode);
  const bool fits = regular && static_cast<unsigned long long>(st.st_size) <= max_bytes;
  std::string text;
  int err = 0;
  if (fits) {
    text.resize(static_cast<size_t>(st.st_size));
    size_t got = 0;
    while (got < text.size()) {
      const ssize_t n = ::read(fd, text.data() + got, text.size() - got);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        err = n < 0 ? errno : 0;
        break;
      }
      got += static_cast<size_t>(n);
    }
    text.resize(got);  // a file that shrank meanwhile: what it holds now
  }
  ::close(fd);
  RequireInput(regular, "cannot read '" + path + "': not a regular file (a pipe, a device or a folder)");
  RequireInput(fits, "cannot read '" + path + "': " + std::to_string(st.st_size) +
                         " bytes, over the limit of " + std::to_string(max_bytes) + " for this input");
  if (err != 0) throw InputError("cannot read '" + path + "': " + std::strerror(err));
  return text;
}

nlohmann::json ReadJsonFile(const std::string& path) {
  const std::string text = ReadTextFile(path);
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    throw InputError("cannot parse '" + path + "' as JSON: " + e.what());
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
