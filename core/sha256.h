// SHA-256 (FIPS 180-4) of files and bytes, for the input hashes in the
// sidecar JSON of every output (provenance). A small implementation of the
// standard, checked against its published test vectors (core_test), rather
// than OpenSSL's libcrypto: hashing a few input files is not a hot path, and
// it keeps the library, its installed CMake config and the Python package free
// of one more link dependency.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>

namespace lgtsim {

class Sha256 {
 public:
  Sha256();
  void Update(const void* data, size_t bytes);
  // The digest as 64 lowercase hex digits; the object is spent afterwards.
  std::string HexDigest();

 private:
  void Block(const uint8_t* p);
  uint32_t h_[8];
  uint8_t buffer_[64];
  size_t buffered_ = 0;
  uint64_t total_bytes_ = 0;
};

std::string Sha256Hex(const std::string& bytes);
// The hash of a file's bytes; throws Error naming the file when it cannot be read.
std::string Sha256File(const std::string& path);

}  // namespace lgtsim
