#include "dnmap/install_dirs.hpp"

#include <dlfcn.h>

#include <filesystem>
#include <system_error>

namespace dnmap {
namespace {

namespace fs = std::filesystem;

// <dir of `file`>/../share/dnmap/<name>, or empty when `file` is unknown.
std::string share_dir_beside(const fs::path& file, std::string_view name) {
  if (file.empty()) return {};
  std::error_code ec;
  const fs::path real = fs::weakly_canonical(file, ec);
  const fs::path& base = ec ? file : real;
  return (base.parent_path().parent_path() / "share" / "dnmap" / fs::path(name)).lexically_normal().string();
}

fs::path executable_path() {
  std::error_code ec;
  const fs::path p = fs::read_symlink("/proc/self/exe", ec);
  return ec ? fs::path() : p;
}

// The shared object (or executable, when linked statically) that holds this function.
fs::path library_path() {
  Dl_info info{};
  if (dladdr(reinterpret_cast<const void*>(&library_path), &info) == 0 || info.dli_fname == nullptr) return {};
  return fs::path(info.dli_fname);
}

}  // namespace

std::vector<std::string> installed_data_dirs(std::string_view name) {
  std::vector<std::string> out;
  for (const fs::path& file : {executable_path(), library_path()}) {
    std::string dir = share_dir_beside(file, name);
    if (!dir.empty() && (out.empty() || out.back() != dir)) out.push_back(std::move(dir));
  }
  return out;
}

std::string data_dir(std::string_view name, std::string_view build_tree_dir) {
  for (const std::string& dir : installed_data_dirs(name)) {
    std::error_code ec;
    if (fs::is_directory(dir, ec)) return dir;
  }
  return std::string(build_tree_dir);
}

}  // namespace dnmap
