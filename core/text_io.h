// Text outputs (JSON, CSV, Markdown, encoded image bytes) written the way
// WriteImage writes images (core/image.h): to a temporary file beside the
// target, renamed into place, so a failed command never leaves a partial
// file; text and JSON inputs read with the file named in every error. JSON
// has no infinity: JsonNumber writes +-infinity as the strings "inf" /
// "-inf" and JsonToDouble reads them back. Errors throw lgtsim::Error.
#pragma once
#include <nlohmann/json.hpp>

#include <filesystem>
#include <initializer_list>
#include <string>
#include <string_view>

namespace lgtsim {

// Throws unless the folder of `path` exists (the file itself may not).
void RequireWritableTextPath(const std::string& path);
// Renames a fully written temporary file `tmp` onto `path` (atomic on one
// file system) and syncs the folder; on failure removes `tmp` and throws
// naming `path`.
void CommitWrittenFile(const std::filesystem::path& tmp, const std::string& path);
// Writes `parts` one after another to `file` (created or truncated), every
// write checked for a short count, then fsync'ed and closed; on any failure
// (a full disk, EFBIG beyond `ulimit -f`, EIO at fsync) removes `file` and
// throws Error naming `target` and the system's reason. Every byte lgtsim
// writes goes through here (images are encoded in memory first).
void WriteFileDurably(const std::filesystem::path& file, std::initializer_list<std::string_view> parts,
                      const std::string& target);

// A temporary output registered for as long as it may exist on disk, so that
// the handler RemoveTemporariesOnSignal installs can remove it when SIGINT,
// SIGTERM or SIGHUP ends the process mid-write (up to 64 at once; more are
// written unregistered). Registration copies the path into a fixed slot; the
// handler makes only async-signal-safe system calls: unlink() for a file; for
// a folder of files only (one written file by file and renamed into place at
// the end, as lgtsim animate's PNG frames), open, getdents64, unlinkat and
// rmdir, which neither allocate nor lock. The path need not exist yet.
enum class TemporaryKind { kFile, kFolder };
class RegisteredTemporary {
 public:
  explicit RegisteredTemporary(const std::filesystem::path& tmp, TemporaryKind kind = TemporaryKind::kFile);
  RegisteredTemporary(RegisteredTemporary&& other) noexcept;
  ~RegisteredTemporary();
  RegisteredTemporary(const RegisteredTemporary&) = delete;
  RegisteredTemporary& operator=(const RegisteredTemporary&) = delete;

 private:
  int slot_;  // -1: not registered
};
// Installs the handler for SIGINT, SIGTERM and SIGHUP (not where the signal
// is ignored, as for a background job): it unlinks every registered
// temporary, then restores the default action and re-raises the signal, so
// the process still ends by it (exit status 128 + signal in a shell).
void RemoveTemporariesOnSignal();

// Writes `text` (any bytes) atomically; throws Error on failure.
void WriteTextFile(const std::string& path, const std::string& text);

// A file fully written to its temporary beside `target` but not yet in place:
// Commit renames it onto the target (CommitWrittenFile); destroyed uncommitted,
// it removes the temporary. Two outputs that must appear together (an image
// and its sidecar JSON) are both written first, then committed.
class PendingFile {
 public:
  PendingFile(std::filesystem::path tmp, std::string target);
  PendingFile(PendingFile&& other) noexcept;
  PendingFile& operator=(PendingFile&&) = delete;
  PendingFile(const PendingFile&) = delete;
  ~PendingFile();
  void Commit();
  const std::string& target() const { return target_; }

 private:
  std::filesystem::path tmp_;
  std::string target_;
  bool done_ = false;
  RegisteredTemporary registered_;  // a signal before Commit removes tmp_ too
};
// The temporary name WriteTextFile and WriteImage write `target` to: hidden,
// in the same folder (so the rename is atomic), unique to this process:
// .STEM.tmpPID_N.EXT. The first call for a folder removes the temporaries
// there that a process no longer running left behind (SIGKILL, power loss).
std::filesystem::path TemporaryPathFor(const std::string& target);
// `text` written to TemporaryPathFor(path), to commit later.
PendingFile WriteTextPending(const std::string& path, const std::string& text);
// Reads a whole text file; throws Error when it cannot, when `path` is not a
// regular file (a FIFO would block forever, /dev/zero never end: both are
// refused before any read) or when it holds more than `max_bytes`.
std::string ReadTextFile(const std::string& path, size_t max_bytes = size_t{256} << 20);
// Parses a JSON file; throws Error naming the file on a syntax error.
nlohmann::json ReadJsonFile(const std::string& path);

// A double as JSON: finite values as numbers, +-infinity as "inf" / "-inf".
nlohmann::json JsonNumber(double v);
// The inverse: a number, or "inf" / "-inf".
double JsonToDouble(const nlohmann::json& j);

}  // namespace lgtsim
