#include "core/text_io.h"

#include <atomic>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <unistd.h>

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

std::filesystem::path TemporaryPathFor(const std::string& target) {
  static std::atomic<unsigned> counter{0};  // threads of one process (batch) write side by side
  const std::filesystem::path t(target);
  return t.parent_path() / ("." + t.stem().string() + ".tmp" + std::to_string(::getpid()) + "_" +
                            std::to_string(counter++) + t.extension().string());
}

PendingFile::PendingFile(std::filesystem::path tmp, std::string target)
    : tmp_(std::move(tmp)), target_(std::move(target)) {}
PendingFile::PendingFile(PendingFile&& o) noexcept : tmp_(std::move(o.tmp_)), target_(std::move(o.target_)), done_(o.done_) {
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

void WriteTextFile(const std::string& path, const std::string& text) { WriteTextPending(path, text).Commit(); }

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
