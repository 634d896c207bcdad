// A temporary folder registered with the signal handler of core/text_io.h
// (RemoveTemporariesOnSignal) beside its temporary files: when SIGINT, SIGTERM
// or SIGHUP ends the process mid-write, the handler empties the folder of its
// files and removes it (open, getdents64, unlinkat, rmdir: system calls that
// neither allocate nor lock). For a folder written file by file and renamed
// into place at the end (lgtsim animate's PNG frames). It shares the 64 slots
// of RegisteredTemporary (core/text_io.cpp).
#pragma once
#include <filesystem>

namespace lgtsim {

class RegisteredTemporaryFolder {
 public:
  // `folder` holds files only (no subfolders), and need not exist yet.
  explicit RegisteredTemporaryFolder(const std::filesystem::path& folder);
  RegisteredTemporaryFolder(RegisteredTemporaryFolder&& other) noexcept;
  ~RegisteredTemporaryFolder();
  RegisteredTemporaryFolder(const RegisteredTemporaryFolder&) = delete;
  RegisteredTemporaryFolder& operator=(const RegisteredTemporaryFolder&) = delete;

 private:
  int slot_;  // -1: not registered
};

}  // namespace lgtsim
