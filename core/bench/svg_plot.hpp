#pragma once
// Scatter and line plots as standalone SVG: axes with round ticks, labels, legend. The benchmarks' (the
// quality benchmark plots quality against storage), so it lives with them, not in the library.
#include <filesystem>
#include <string>
#include <vector>

namespace dnmap {

struct PlotSeries {
  std::string label;              // legend entry; empty: not in the legend
  std::vector<double> x, y;       // same length
  std::vector<std::string> tags;  // optional text beside each point (e.g. "8 bit"); empty or one per point
  bool line = true;               // join the points in order
  bool markers = true;            // draw a marker at each point
};

struct PlotOptions {
  std::string title, x_label, y_label;
  bool log_x = false, log_y = false;  // log axes need positive values
  int width = 760, height = 480;      // pixels
};

// Throws dnmap::Error on mismatched lengths, non-finite values, or non-positive values on a log axis.
std::string svg_plot(const std::vector<PlotSeries>& series, const PlotOptions& options);
void write_svg_plot(const std::filesystem::path& path, const std::vector<PlotSeries>& series,
                    const PlotOptions& options);

// Where a data value lands on the canvas, for tests and annotations: the plot's data-to-pixel map.
struct PlotFrame {
  double x0, x1, y0, y1;            // axis range in data units (log10 of them on log axes)
  double left, right, top, bottom;  // plot area in pixels
  bool log_x, log_y;
  double px(double x) const;
  double py(double y) const;
};
PlotFrame plot_frame(const std::vector<PlotSeries>& series, const PlotOptions& options);

}  // namespace dnmap
