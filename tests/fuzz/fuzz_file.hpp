#pragma once
// The file readers take paths: a fuzzer writes each input to a file of its own (in /dev/shm when it is
// there, so no disk is touched) under the extension the reader dispatches on.
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <string>

namespace dnmap::fuzz {

inline std::filesystem::path input_file(const std::string& extension, const uint8_t* data, size_t size) {
  static const std::filesystem::path dir =
      std::filesystem::exists("/dev/shm") ? "/dev/shm" : std::filesystem::temp_directory_path();
  const auto path = dir / ("dnmap_fuzz_" + std::to_string(::getpid()) + extension);
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) std::abort();
  if (size && std::fwrite(data, 1, size, f) != size) std::abort();
  std::fclose(f);
  return path;
}

}  // namespace dnmap::fuzz
