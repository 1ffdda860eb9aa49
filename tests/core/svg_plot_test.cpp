#include "svg_plot.hpp"

#include <gtest/gtest.h>

#include <regex>

#include "dnmap/types.hpp"

namespace dnmap {
namespace {

size_t count(const std::string& text, const std::string& what) {
  size_t n = 0;
  for (size_t p = text.find(what); p != std::string::npos; p = text.find(what, p + 1)) ++n;
  return n;
}

// The data markers of the plot (legend markers excluded: they sit right of the plot area).
std::vector<std::pair<double, double>> markers(const std::string& svg, double right) {
  std::vector<std::pair<double, double>> out;
  const std::regex circle(R"re(<circle cx="([-0-9.]+)" cy="([-0-9.]+)")re");
  for (auto it = std::sregex_iterator(svg.begin(), svg.end(), circle); it != std::sregex_iterator(); ++it) {
    const double cx = std::stod((*it)[1]), cy = std::stod((*it)[2]);
    if (cx <= right + 0.01) out.emplace_back(cx, cy);
  }
  return out;
}

TEST(SvgPlot, LinearAxesPlaceThePointsWhereTheTicksSay) {
  PlotSeries a{"dnmap", {0, 2.5, 10}, {0.5, 0.75, 1.0}, {}, true, true};
  PlotOptions o;
  o.title = "F-score vs storage";
  o.x_label = "storage (kB)";
  o.y_label = "F-score";
  const std::string svg = svg_plot({a}, o);
  const PlotFrame f = plot_frame({a}, o);
  // Round ranges cover the data: x 0..10, y 0.5..1.
  EXPECT_DOUBLE_EQ(f.x0, 0.0);
  EXPECT_DOUBLE_EQ(f.x1, 10.0);
  EXPECT_NEAR(f.y0, 0.5, 1e-12);
  EXPECT_NEAR(f.y1, 1.0, 1e-12);
  const auto pts = markers(svg, f.right);
  ASSERT_EQ(pts.size(), 3u);
  // Independent of PlotFrame: the ends of the data sit on the plot area's corners, the middle a quarter in.
  EXPECT_NEAR(pts[0].first, f.left, 0.01);
  EXPECT_NEAR(pts[0].second, f.bottom, 0.01);
  EXPECT_NEAR(pts[2].first, f.right, 0.01);
  EXPECT_NEAR(pts[2].second, f.top, 0.01);
  EXPECT_NEAR(pts[1].first, f.left + 0.25 * (f.right - f.left), 0.01);
  EXPECT_NEAR(pts[1].second, (f.top + f.bottom) / 2, 0.01);
  EXPECT_NE(svg.find(">F-score vs storage<"), std::string::npos);
  EXPECT_NE(svg.find(">storage (kB)<"), std::string::npos);
  EXPECT_NE(svg.find(">dnmap</text>"), std::string::npos);  // legend
  for (const char* tick : {">0.5<", ">0.6<", ">0.7<", ">0.9<", ">1<", ">0<", ">2<", ">10<"})
    EXPECT_NE(svg.find(tick), std::string::npos) << tick;  // round ticks on both axes
  EXPECT_EQ(count(svg, "<svg"), 1u);
  EXPECT_EQ(count(svg, "<g"), count(svg, "</g>"));
  EXPECT_EQ(svg.substr(svg.size() - 7), "</svg>\n");
}

TEST(SvgPlot, LogAxisDecadesAndTags) {
  PlotSeries s{"vq", {1, 10, 1000}, {0.2, 0.4, 0.9}, {"4 bit", "6 bit", "8 bit"}, false, true};
  PlotSeries t{"shine <ref> & co", {50}, {0.95}, {}, false, true};
  PlotOptions o;
  o.log_x = true;
  const std::string svg = svg_plot({s, t}, o);
  const PlotFrame f = plot_frame({s, t}, o);
  EXPECT_DOUBLE_EQ(f.x0, 0.0);
  EXPECT_DOUBLE_EQ(f.x1, 3.0);
  const auto pts = markers(svg, f.right);
  ASSERT_EQ(pts.size(), 4u);
  EXPECT_NEAR(pts[1].first, f.left + (f.right - f.left) / 3.0, 0.01);                     // x = 10
  EXPECT_NEAR(pts[3].first, f.left + std::log10(50.0) / 3.0 * (f.right - f.left), 0.01);  // x = 50
  for (const char* tick : {">1<", ">10<", ">100<", ">1000<"})
    EXPECT_NE(svg.find(tick), std::string::npos) << tick;
  EXPECT_NE(svg.find(">8 bit<"), std::string::npos);
  EXPECT_NE(svg.find("shine &lt;ref&gt; &amp; co"), std::string::npos);
  EXPECT_EQ(svg.find("<ref>"), std::string::npos);
  EXPECT_EQ(count(svg, "<polyline"), 0u);  // markers only
}

TEST(SvgPlot, BadInputIsAnError) {
  PlotOptions o;
  EXPECT_THROW(svg_plot({}, o), Error);
  EXPECT_THROW(svg_plot({PlotSeries{"a", {1, 2}, {1}, {}, true, true}}, o), Error);
  EXPECT_THROW(svg_plot({PlotSeries{"a", {1}, {std::nan("")}, {}, true, true}}, o), Error);
  EXPECT_THROW(svg_plot({PlotSeries{"a", {1, 2}, {1, 2}, {"x"}, true, true}}, o), Error);
  o.log_x = true;
  EXPECT_THROW(svg_plot({PlotSeries{"a", {0, 2}, {1, 2}, {}, true, true}}, o), Error);
  // A single point still gets a sensible frame.
  o.log_x = false;
  const PlotFrame f = plot_frame({PlotSeries{"a", {3}, {3}, {}, true, true}}, o);
  EXPECT_LT(f.x0, 3.0);
  EXPECT_GT(f.x1, 3.0);
}

}  // namespace
}  // namespace dnmap
