#pragma once
// Where an installed program finds its data (DDS profiles, the shipped model, configs, the viewer's page):
// <prefix>/share/dnmap/<name>, with <prefix> the parent of the folder that holds the running executable or
// the dnmap library itself, so an install works from any prefix and needs no source tree. A build tree has
// no share/ folder: there the caller's build-tree path (its source folder) is used instead.
#include <string>
#include <string_view>
#include <vector>

namespace dnmap {

// Candidate folders, most specific first: <exe dir>/../share/dnmap/<name>, <library dir>/../share/dnmap/<name>.
std::vector<std::string> installed_data_dirs(std::string_view name);
// The first candidate that exists as a folder, otherwise `build_tree_dir`.
std::string data_dir(std::string_view name, std::string_view build_tree_dir);

}  // namespace dnmap
