// The latency log's lines are JSON whatever the robot id holds: parsed back by Python's json (an
// independent parser), each names the id byte for byte (invalid UTF-8 replaced by U+FFFD).
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "dnmap/server/latency_log.hpp"

namespace dnmap::server {
namespace {

std::string hex(const std::string& bytes) {
  std::string out;
  char buf[3];
  for (const unsigned char c : bytes) {
    std::snprintf(buf, sizeof(buf), "%02x", c);
    out += buf;
  }
  return out;
}

TEST(LatencyLog, HostileRobotIdsParseBackExactly) {
  const std::vector<std::string> ids = {"robot_1",      "quote\"inside", "back\\slash\\",   "tab\tnew\nline\r",
                                        "bell\x07nul", "caf\xc3\xa9 \xe6\xbc\xa2", "\"}, {\"x\": 1", "\x7f\x1f"};
  const auto file = std::filesystem::temp_directory_path() / ("dnmap_latency_" + std::to_string(getpid()) + ".jsonl");
  {
    std::ofstream out(file);
    uint64_t seq = 0;
    for (const auto& id : ids) out << latency_line({id, seq++, RegionKey{-2, 3}, 7, 100.25, 101.5}) << "\n";
    out << latency_line({"bad\xff utf8", seq, RegionKey{0, 0}, 1, 0, 0}) << "\n";
  }
  const std::string cmd =
      "/usr/bin/python3 -c 'import json,sys\n"
      "for l in open(sys.argv[1]):\n"
      "  j=json.loads(l); print(j[\"robot\"].encode().hex(), j[\"seq\"], j[\"region\"][0], j[\"region\"][1], "
      "j[\"tile_version\"], j[\"latency_s\"])' " +
      file.string();
  FILE* p = ::popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::vector<std::string> got;
  char line[512];
  while (std::fgets(line, sizeof(line), p)) got.emplace_back(line);
  EXPECT_EQ(::pclose(p), 0) << "python could not parse " << file;
  std::filesystem::remove(file);
  ASSERT_EQ(got.size(), ids.size() + 1);
  for (size_t i = 0; i < ids.size(); ++i)
    EXPECT_EQ(got[i], hex(ids[i]) + " " + std::to_string(i) + " -2 3 7 1.25\n") << "id #" << i;
  EXPECT_EQ(got.back(), hex("bad\xef\xbf\xbd utf8") + " " + std::to_string(ids.size()) + " 0 0 1 0.0\n");
}

}  // namespace
}  // namespace dnmap::server
