#include "dnmap/cli/progress.hpp"

#include <unistd.h>

#include <cstdio>

namespace dnmap::cli {

std::string format_duration(double seconds) {
  if (!(seconds >= 0.0) || seconds > 1e7) return "--:--";
  const long s = static_cast<long>(seconds + 0.5);
  char buf[32];
  if (s >= 3600)
    std::snprintf(buf, sizeof(buf), "%ld:%02ld:%02ld", s / 3600, s / 60 % 60, s % 60);
  else
    std::snprintf(buf, sizeof(buf), "%02ld:%02ld", s / 60, s % 60);
  return buf;
}

ProgressBar::ProgressBar(std::string label, long total, bool enabled)
    : label_(std::move(label)),
      total_(total > 0 ? total : 1),
      enabled_(enabled),
      tty_(::isatty(STDERR_FILENO) == 1),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_ - std::chrono::seconds(1)) {}

void ProgressBar::update(long done, const std::string& status) {
  last_done_ = done;
  if (!enabled_) return;
  const auto now = std::chrono::steady_clock::now();
  if (tty_) {
    if (now - last_draw_ < std::chrono::milliseconds(200)) return;  // at most 5 redraws a second
  } else {
    // A line per 10 % (or per 30 s on long steps) keeps logs short but alive.
    const int decile = static_cast<int>(10 * done / total_);
    if (decile == last_decile_ && now - last_draw_ < std::chrono::seconds(30)) return;
    last_decile_ = decile;
  }
  last_draw_ = now;
  draw(done, status, false);
}

void ProgressBar::finish(const std::string& status) {
  if (!enabled_) return;
  const long done = last_done_ > 0 ? last_done_ : total_;
  if (!tty_ && drawn_done_ == done) return;
  draw(done, status, true);
}

void ProgressBar::draw(long done, const std::string& status, bool final) {
  drawn_done_ = done;
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double frac = static_cast<double>(done) / static_cast<double>(total_);
  const double eta = done > 0 ? elapsed * (1.0 - frac) / frac : -1.0;
  const double rate = elapsed > 0 ? static_cast<double>(done) / elapsed : 0.0;
  char tail[160];
  std::snprintf(tail, sizeof(tail), " %ld/%ld %5.1f%% %.1f/s elapsed %s ETA %s", done, total_, 100.0 * frac,
                rate, format_duration(elapsed).c_str(), final ? "00:00" : format_duration(eta).c_str());
  if (tty_) {
    constexpr int kWidth = 28;
    const int fill = static_cast<int>(frac * kWidth);
    std::string bar(static_cast<std::size_t>(fill), '#');
    bar.resize(kWidth, '.');
    std::fprintf(stderr, "\r\033[K%s [%s]%s %s%s", label_.c_str(), bar.c_str(), tail, status.c_str(),
                 final ? "\n" : "");
  } else {
    std::fprintf(stderr, "%s%s %s\n", label_.c_str(), tail, status.c_str());
  }
  std::fflush(stderr);
}

StatusLine::StatusLine(std::string label, bool enabled, double period)
    : label_(std::move(label)),
      enabled_(enabled),
      tty_(::isatty(STDERR_FILENO) == 1),
      period_(std::chrono::duration_cast<std::chrono::steady_clock::duration>(
          std::chrono::duration<double>(period))),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_ - std::chrono::hours(1)) {}

void StatusLine::update(const std::string& status) {
  if (!enabled_) return;
  const auto now = std::chrono::steady_clock::now();
  if (now - last_draw_ < (tty_ ? std::chrono::milliseconds(200) : period_)) return;
  last_draw_ = now;
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  if (tty_) {
    std::fprintf(stderr, "\r\033[K%s%s (%s)", label_.c_str(), status.c_str(),
                 format_duration(elapsed).c_str());
    open_ = true;
  } else {
    std::fprintf(stderr, "%s%s (%s)\n", label_.c_str(), status.c_str(), format_duration(elapsed).c_str());
  }
  std::fflush(stderr);
}

void StatusLine::finish(const std::string& status) {
  if (!enabled_) return;
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  std::fprintf(stderr, "%s%s%s (%s)\n", open_ ? "\r\033[K" : "", label_.c_str(), status.c_str(),
               format_duration(elapsed).c_str());
  std::fflush(stderr);
  open_ = false;
}

}  // namespace dnmap::cli
