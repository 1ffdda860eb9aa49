#include "svg_plot.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "dnmap/types.hpp"

namespace dnmap {
namespace {

// A colour-blind-safe palette (Okabe-Ito), cycled over the series.
constexpr const char* kPalette[] = {"#0072B2", "#D55E00", "#009E73", "#CC79A7",
                                    "#E69F00", "#56B4E9", "#000000"};
constexpr int kPaletteSize = sizeof(kPalette) / sizeof(kPalette[0]);

std::string escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        if (static_cast<unsigned char>(c) >= 0x20 || c == '\t') out += c;  // XML forbids most controls
    }
  }
  return out;
}

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2f", v);
  return buf;
}

// Tick label: short, without trailing zeros.
std::string tick_text(double v) {
  char buf[32];
  if (v != 0.0 && (std::abs(v) >= 1e5 || std::abs(v) < 1e-3))
    std::snprintf(buf, sizeof(buf), "%.0e", v);
  else
    std::snprintf(buf, sizeof(buf), "%.6g", v);
  return buf;
}

// A round step (1, 2 or 5 times a power of ten) giving about `target` intervals over the span.
double nice_step(double span, int target) {
  const double raw = span / target, mag = std::pow(10.0, std::floor(std::log10(raw))), f = raw / mag;
  return (f < 1.5 ? 1.0 : f < 3.5 ? 2.0 : f < 7.5 ? 5.0 : 10.0) * mag;
}

// Axis range in axis units (log10 for log axes), widened to whole ticks.
void axis_range(std::vector<double> v, bool log, double& lo, double& hi) {
  if (log)
    for (double& x : v) x = std::log10(x);
  lo = *std::min_element(v.begin(), v.end());
  hi = *std::max_element(v.begin(), v.end());
  if (hi - lo < 1e-12) {  // a single value: give it some room
    const double pad = log ? 0.5 : std::max(1.0, std::abs(lo) * 0.1);
    lo -= pad;
    hi += pad;
  }
  if (log) {
    lo = std::floor(lo);
    hi = std::ceil(hi);
  } else {
    const double step = nice_step(hi - lo, 5);
    lo = std::floor(lo / step) * step;
    hi = std::ceil(hi / step) * step;
  }
}

std::vector<double> ticks(double lo, double hi, bool log) {
  std::vector<double> t;
  if (log) {
    for (double e = lo; e <= hi + 1e-9; e += 1.0) t.push_back(e);
    return t;
  }
  const double step = nice_step(hi - lo, 5);
  const int n = static_cast<int>(std::llround((hi - lo) / step));
  for (int i = 0; i <= n; ++i) {
    const double v = lo + i * step;  // by index, so that rounding does not accumulate
    t.push_back(std::abs(v) < step * 1e-9 ? 0.0 : v);
  }
  return t;
}

void validate(const std::vector<PlotSeries>& series, const PlotOptions& o) {
  if (o.width < 200 || o.height < 150 || o.width > 10000 || o.height > 10000)
    throw Error("svg_plot: width/height must be in [200, 10000] x [150, 10000]");
  size_t points = 0;
  for (const auto& s : series) {
    const std::string name = "svg_plot: series '" + s.label + "'";
    if (s.x.size() != s.y.size())
      throw Error(name + " has " + std::to_string(s.x.size()) + " x but " + std::to_string(s.y.size()) +
                  " y values");
    if (!s.tags.empty() && s.tags.size() != s.x.size())
      throw Error(name + ": tags must be empty or one per point");
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i]))
        throw Error(name + ": point " + std::to_string(i) + " is not finite");
      if (o.log_x && s.x[i] <= 0)
        throw Error(name + ": x must be > 0 on a log axis (point " + std::to_string(i) + ")");
      if (o.log_y && s.y[i] <= 0)
        throw Error(name + ": y must be > 0 on a log axis (point " + std::to_string(i) + ")");
    }
    points += s.x.size();
  }
  if (points == 0) throw Error("svg_plot: nothing to plot");
}

}  // namespace

double PlotFrame::px(double x) const {
  const double v = log_x ? std::log10(x) : x;
  return left + (v - x0) / (x1 - x0) * (right - left);
}

double PlotFrame::py(double y) const {
  const double v = log_y ? std::log10(y) : y;
  return bottom - (v - y0) / (y1 - y0) * (bottom - top);
}

PlotFrame plot_frame(const std::vector<PlotSeries>& series, const PlotOptions& o) {
  validate(series, o);
  std::vector<double> xs, ys;
  for (const auto& s : series) {
    xs.insert(xs.end(), s.x.begin(), s.x.end());
    ys.insert(ys.end(), s.y.begin(), s.y.end());
  }
  PlotFrame f;
  axis_range(xs, o.log_x, f.x0, f.x1);
  axis_range(ys, o.log_y, f.y0, f.y1);
  f.log_x = o.log_x;
  f.log_y = o.log_y;
  // Margins leave room for tick labels, axis labels and the title; the legend sits on the right.
  bool legend = false;
  for (const auto& s : series) legend |= !s.label.empty();
  f.left = 70;
  f.right = o.width - (legend ? 190.0 : 25.0);
  f.top = o.title.empty() ? 20 : 45;
  f.bottom = o.height - 55;
  return f;
}

std::string svg_plot(const std::vector<PlotSeries>& series, const PlotOptions& o) {
  const PlotFrame f = plot_frame(series, o);
  std::ostringstream s;
  s << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << o.width << "\" height=\"" << o.height
    << "\" viewBox=\"0 0 " << o.width << " " << o.height
    << "\" font-family=\"sans-serif\" font-size=\"12\">\n";
  s << "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  if (!o.title.empty())
    s << "<text x=\"" << num((f.left + f.right) / 2) << "\" y=\"25\" text-anchor=\"middle\" font-size=\"15\">"
      << escape(o.title) << "</text>\n";

  // Grid, ticks and tick labels.
  s << "<g class=\"axes\" stroke=\"#ccc\" stroke-width=\"1\">\n";
  for (double t : ticks(f.x0, f.x1, o.log_x)) {
    const double x = f.left + (t - f.x0) / (f.x1 - f.x0) * (f.right - f.left);
    s << "<line x1=\"" << num(x) << "\" y1=\"" << num(f.top) << "\" x2=\"" << num(x) << "\" y2=\""
      << num(f.bottom) << "\"/>\n<text stroke=\"none\" fill=\"black\" x=\"" << num(x) << "\" y=\""
      << num(f.bottom + 18) << "\" text-anchor=\"middle\">"
      << escape(tick_text(o.log_x ? std::pow(10.0, t) : t)) << "</text>\n";
  }
  for (double t : ticks(f.y0, f.y1, o.log_y)) {
    const double y = f.bottom - (t - f.y0) / (f.y1 - f.y0) * (f.bottom - f.top);
    s << "<line x1=\"" << num(f.left) << "\" y1=\"" << num(y) << "\" x2=\"" << num(f.right) << "\" y2=\""
      << num(y) << "\"/>\n<text stroke=\"none\" fill=\"black\" x=\"" << num(f.left - 8) << "\" y=\""
      << num(y + 4) << "\" text-anchor=\"end\">" << escape(tick_text(o.log_y ? std::pow(10.0, t) : t))
      << "</text>\n";
  }
  s << "</g>\n<rect x=\"" << num(f.left) << "\" y=\"" << num(f.top) << "\" width=\"" << num(f.right - f.left)
    << "\" height=\"" << num(f.bottom - f.top) << "\" fill=\"none\" stroke=\"black\"/>\n";
  if (!o.x_label.empty())
    s << "<text x=\"" << num((f.left + f.right) / 2) << "\" y=\"" << num(o.height - 15.0)
      << "\" text-anchor=\"middle\">" << escape(o.x_label) << "</text>\n";
  if (!o.y_label.empty())
    s << "<text transform=\"translate(18 " << num((f.top + f.bottom) / 2)
      << ") rotate(-90)\" text-anchor=\"middle\">" << escape(o.y_label) << "</text>\n";

  // Series: polyline, markers, tags; then the legend.
  int legend_row = 0;
  for (size_t k = 0; k < series.size(); ++k) {
    const PlotSeries& ser = series[k];
    const char* colour = kPalette[k % kPaletteSize];
    s << "<g class=\"series\" data-label=\"" << escape(ser.label) << "\">\n";
    if (ser.line && ser.x.size() > 1) {
      s << "<polyline fill=\"none\" stroke=\"" << colour << "\" stroke-width=\"2\" points=\"";
      for (size_t i = 0; i < ser.x.size(); ++i)
        s << (i ? " " : "") << num(f.px(ser.x[i])) << "," << num(f.py(ser.y[i]));
      s << "\"/>\n";
    }
    for (size_t i = 0; i < ser.x.size(); ++i) {
      if (ser.markers)
        s << "<circle cx=\"" << num(f.px(ser.x[i])) << "\" cy=\"" << num(f.py(ser.y[i]))
          << "\" r=\"4\" fill=\"" << colour << "\"/>\n";
      if (!ser.tags.empty() && !ser.tags[i].empty())
        s << "<text x=\"" << num(f.px(ser.x[i]) + 6) << "\" y=\"" << num(f.py(ser.y[i]) - 6)
          << "\" font-size=\"10\" fill=\"" << colour << "\">" << escape(ser.tags[i]) << "</text>\n";
    }
    s << "</g>\n";
    if (ser.label.empty()) continue;
    const double ly = f.top + 10 + 20.0 * legend_row++, lx = f.right + 15;
    if (ser.line || !ser.markers)
      s << "<line x1=\"" << num(lx) << "\" y1=\"" << num(ly) << "\" x2=\"" << num(lx + 24) << "\" y2=\""
        << num(ly) << "\" stroke=\"" << colour << "\" stroke-width=\"2\"/>\n";
    if (ser.markers)
      s << "<circle cx=\"" << num(lx + 12) << "\" cy=\"" << num(ly) << "\" r=\"4\" fill=\"" << colour
        << "\"/>\n";
    s << "<text x=\"" << num(lx + 32) << "\" y=\"" << num(ly + 4) << "\">" << escape(ser.label)
      << "</text>\n";
  }
  s << "</svg>\n";
  return s.str();
}

void write_svg_plot(const std::filesystem::path& path, const std::vector<PlotSeries>& series,
                    const PlotOptions& options) {
  const std::string svg = svg_plot(series, options);
  std::ofstream out(path);
  if (!out) throw Error("cannot open '" + path.string() + "' for writing");
  out << svg;
  if (!out) throw Error("failed writing '" + path.string() + "'");
}

}  // namespace dnmap
