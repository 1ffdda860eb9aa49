// `dnmap bench quality` on a tiny simulated street: the files it writes exist and parse, with one row per
// selected method and the values the report returned.
#include "quality_bench.hpp"

#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "pipeline_test_util.hpp"

namespace dnmap {
namespace {

namespace fs = std::filesystem;

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

size_t count(const std::string& text, const std::string& what) {
  size_t n = 0;
  for (size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

bench::QualityOptions tiny_options(const fs::path& out) {
  bench::QualityOptions o;
  o.out = out;
  o.city.blocks_x = o.city.blocks_y = 1;
  o.city.lot_size = 12.0;
  o.route.scans = 2;
  o.route.spacing = 2.0;
  o.lidar.beams = 16;
  o.lidar.columns = 180;
  o.lidar.max_range = 20.0;
  o.iterations = 50;
  o.ablation_iterations = 50;
  o.ablation_every = 25;
  o.speed_iterations = 5;
  o.methods = "shine,dnmap-8";
  o.overrides = {"data.max_range=15", "train.batch=512", "eval.sample_count=30000",
                 "mesh.min_component_triangles=0", "mesh.resolution=0.2"};
  return o;
}

TEST(QualityBench, WritesMarkdownJsonAndSvgWithOneRowPerMethod) {
  const fs::path out = fs::temp_directory_path() / ("dnmap_quality_test_" + std::to_string(::getpid()));
  fs::remove_all(out);
  const bench::QualityReport report = bench::run_quality_bench(tiny_options(out));
  ASSERT_EQ(report.table1.size(), 2u);
  EXPECT_EQ(report.table1[0].method.label(), "shine");  // the paper's row order
  EXPECT_EQ(report.table1[1].method.label(), "dnmap-8");
  // Shine stores D floats per corner at every level; dnmap 8 bits per corner and level plus level-0 floats.
  EXPECT_GT(report.table1[0].storage.rep_bytes, report.table1[1].storage.rep_bytes);

  const YAML::Node js = YAML::Load(slurp(out / "quality.json"));
  EXPECT_EQ(js["bench"].as<std::string>(), "quality");
  EXPECT_EQ(js["iterations"].as<int>(), 50);
  ASSERT_EQ(js["table1"].size(), 2u);
  for (size_t i = 0; i < 2; ++i) {
    const YAML::Node row = js["table1"][i];
    EXPECT_EQ(row["method"].as<std::string>(), report.table1[i].method.label());
    for (const char* key : {"acc_cm", "com_cm", "chamfer_l1_cm", "f_score_pct", "rep_kb", "total_kb",
                            "own_kb", "train_s", "time_s"})
      ASSERT_TRUE(row[key].IsDefined()) << key;
    EXPECT_NEAR(row["f_score_pct"].as<double>(), 100 * report.table1[i].metrics.f_score, 1e-3);
    EXPECT_NEAR(row["own_kb"].as<double>(), report.table1[i].storage.own_bytes / 1000.0, 1e-2);
    EXPECT_GE(row["total_kb"].as<double>(), row["rep_kb"].as<double>());
    EXPECT_GT(row["f_score_pct"].as<double>(), 0.0);  // even 50 steps put some surface within 10 cm
  }
  const YAML::Node ab = js["ablation"];
  EXPECT_EQ(ab["every"].as<int>(), 25);
  ASSERT_EQ(ab["rows"].size(), 2u);
  for (size_t i = 0; i < 2; ++i) {
    const YAML::Node row = ab["rows"][i];
    ASSERT_EQ(row["checkpoints"].size(), 2u);
    EXPECT_EQ(row["checkpoints"][1].as<int>(), 50);
    ASSERT_EQ(row["f_score_pct"].size(), 2u);
    EXPECT_GT(row["it_per_s_basic"].as<double>(), 0.0);
    EXPECT_GT(row["it_per_s_efficient"].as<double>(), 0.0);
    EXPECT_GT(row["it_per_s_training"].as<double>(), 0.0);
  }

  const std::string md = slurp(out / "quality.md");
  EXPECT_NE(md.find("| Method | Bits | Acc (cm) | Com (cm) | C-l1 (cm) | F-score (%) | Rep kB | Total kB |"),
            std::string::npos);
  // One row in each table: Table 1, its recall by orientation and range, Table 3.
  EXPECT_EQ(count(md, "| shine | - |"), 3u);
  EXPECT_EQ(count(md, "| dnmap | 8 |"), 3u);
  EXPECT_NE(md.find("| horizontal ("), std::string::npos);
  EXPECT_NE(md.find("| 0-10 m ("), std::string::npos);
  EXPECT_NE(md.find("F@25 | F@50 |"), std::string::npos);

  const std::string svg = slurp(out / "quality.svg");
  EXPECT_EQ(svg.rfind("<svg", 0) == 0 || svg.rfind("<?xml", 0) == 0, true);
  EXPECT_NE(svg.find("</svg>"), std::string::npos);
  EXPECT_NE(svg.find(">shine<"), std::string::npos);
  EXPECT_NE(svg.find(">dnmap<"), std::string::npos);
  EXPECT_TRUE(fs::exists(out / "sim" / "robot_0" / "poses.txt"));
  fs::remove_all(out);
}

TEST(QualityBench, MethodSelection) {
  const auto all = bench::table1_methods();
  ASSERT_EQ(all.size(), 10u);
  EXPECT_EQ(all.front().label(), "vq-4");
  EXPECT_EQ(all.back().label(), "dnmap-8");
  const auto vq = bench::select_methods(all, "vq,dnmap-6", all);
  ASSERT_EQ(vq.size(), 4u);
  EXPECT_EQ(vq[3].label(), "dnmap-6");
  EXPECT_EQ(bench::select_methods(all, "", all).size(), 10u);
  EXPECT_EQ(bench::ablation_methods().size(), 11u);
  EXPECT_NE(test_util::error_of([&] { bench::select_methods(all, "dnmap-7", all); }).find("'dnmap-7'"),
            std::string::npos);
}

TEST(QualityBench, BadOverrideNamesTheKey) {
  bench::QualityOptions o = tiny_options(fs::temp_directory_path() / "dnmap_quality_bad");
  o.overrides = {"model.nonsense=1"};
  EXPECT_NE(test_util::error_of([&] { bench::run_quality_bench(o); }).find("model.nonsense"),
            std::string::npos);
}

}  // namespace
}  // namespace dnmap
