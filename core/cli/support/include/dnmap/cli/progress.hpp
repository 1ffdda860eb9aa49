#pragma once
// A progress bar on stderr: redrawn in place at most 5 times a second on a terminal, plain lines at
// most every 10 % or 30 s (and at the end) when stderr is a file or a pipe.
#include <chrono>
#include <string>

namespace dnmap::cli {

class ProgressBar {
 public:
  ProgressBar(std::string label, long total, bool enabled = true);
  // `done` of `total` steps; `status` is shown after the bar (e.g. the loss).
  void update(long done, const std::string& status = "");
  // Draws the final state and ends the line.
  void finish(const std::string& status = "");

 private:
  void draw(long done, const std::string& status, bool final);
  std::string label_;
  long total_;
  bool enabled_, tty_;
  std::chrono::steady_clock::time_point start_, last_draw_;
  int last_decile_ = -1;
  long last_done_ = 0;
  long drawn_done_ = -1;  // what the last line showed, so finish() does not repeat it
};

// A status without a known total (waiting for tiles, starting a server): redrawn in place at most 5
// times a second on a terminal, otherwise a plain line at most every `period` seconds, on stderr. An
// empty `label` prefix is allowed.
class StatusLine {
 public:
  explicit StatusLine(std::string label, bool enabled = true, double period = 5.0);
  void update(const std::string& status);
  // Prints `status` (always, once) and ends the line.
  void finish(const std::string& status);

 private:
  std::string label_;
  bool enabled_, tty_, open_ = false;
  std::chrono::steady_clock::duration period_;
  std::chrono::steady_clock::time_point start_, last_draw_;
};

std::string format_duration(double seconds);

}  // namespace dnmap::cli
