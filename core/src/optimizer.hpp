#pragma once
// The trainer's optimiser (internal): Adam in torch.optim.Adam's form over the dense parameter groups and
// over the corner rows a batch touches, and the lazy catch-up (Catchup) that moves every row a batch did not
// touch exactly as dense Adam would have, at the cost of the touched rows only.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "dnmap/trainer.hpp"
#include "engine.hpp"
#include "multiversion.hpp"


namespace dnmap::optim {

// One table of a level: values and interleaved [m W][v W] Adam state per row.
struct RowTable {
  float* values;
  float* mv;
  int W;
};

// The entries a thread owns at one level: chunk c's are own[c * kEntries .. + count[c]).
struct OwnEntries {
  static constexpr size_t kEntries = static_cast<size_t>(engine::kChunk) * 8;
  const uint32_t* own;
  const uint32_t* count;
  size_t chunks;
};

struct AdamStep {
  float b1, b2, eps, step, bc2_sqrt;
};

// The Adam step of `iteration` (learning rate after its drop, bias corrections of step iteration + 1).
AdamStep adam_step(const TrainConfig& c, int iteration);

// One Adam update (torch.optim.Adam form, coupled L2 decay) of n parameters; clears the gradient.
void adam_update(const AdamStep& a, float* __restrict p, float* __restrict g, float* __restrict m,
                 float* __restrict v, size_t n, float wd);

// Turns a row's accumulated code gradient into the gradient of its stored parameters.
void chain_row(engine::CodeSource source, const float* values, float* grad, int W);

// Chain to the stored parameters (chain_row) and one Adam step (adam_update) for the rows whose bits are set
// in `bits` (row = first + bit), clearing their gradient. Eight-wide rows run as vectors with the scalar
// code's operations, so both paths give the same numbers.
void update_rows(const AdamStep& a, engine::CodeSource source, uint64_t bits, size_t first, int W,
                 float* __restrict values, float* __restrict grad, float* __restrict mv, int32_t* last,
                 int32_t iteration);

// Dense Adam (torch.optim.Adam: every row of a table moves every step, by its momentum when its gradient is
// zero) at the cost of the rows a batch touches. A row whose gradient was zero in iterations j = a+1 .. b
// has m_j = b1^(j-a) m_a, v_j = b2^(j-a) v_a and moves by sum_j step_j m_j / (s_j + eps) with
// s_j = sqrt(v_j) / bc2_j. To first order in eps / s_j (the second order is below 1e-8 of the motion, under
// float rounding) that is
//   (m_a / sqrt(v_a)) sum_j c_j rho^(j-a) - (eps m_a / v_a) sum_j d_j sigma^(j-a)
// with c_j = step_j bc2_j, d_j = step_j bc2_j^2, rho = b1 / sqrt(b2), sigma = b1 / b2; with the tails
// T(j) = sum_{i>=1} c_{j+i} rho^i each sum is T(a) - rho^(b-a) T(b). Rows where eps / s_j is larger
// (starved of gradient), or betas where the sums diverge, replay the skipped steps with the dense update's
// own operations instead.
struct Catchup {
  const TrainConfig& config;
  const std::vector<std::array<double, 2>>& tails;
  const std::vector<std::array<float, 2>>& steps;
  double rho = 0.0, sigma = 0.0;
  int horizon = 0;      // skipped steps after which a row's further motion is below 1e-9 of it
  bool closed = false;  // the closed form applies (rho, sigma < 1)
  std::vector<double> b1k, b2k, rhok, sigmak, b2h;  // b1^k, b2^k, rho^k, sigma^k, b2^(k/2) for k < kTable

  static constexpr int kTable = 4096;
  static constexpr double kTailCut = 1e-13;

  static std::vector<double> powers(double base) {
    std::vector<double> p(kTable);
    p[0] = 1.0;
    for (int k = 1; k < kTable; ++k) p[k] = p[k - 1] * base;
    return p;
  }
  static double power(const std::vector<double>& table, double base, int k) {
    return k < kTable ? table[k] : std::pow(base, k);
  }
  static int terms(double r) {
    return r <= 0.0 ? 1 : static_cast<int>(std::ceil(std::log(kTailCut) / std::log(r)));
  }

  Catchup(const TrainConfig& c, const std::vector<std::array<double, 2>>& t,
          const std::vector<std::array<float, 2>>& s)
      : config(c), tails(t), steps(s) {
    const double b1 = config.beta1, b2 = config.beta2;
    closed = b2 > 0.0 && b1 < b2;  // then also b1 < sqrt(b2)
    rho = closed ? b1 / std::sqrt(b2) : 0.0;
    sigma = closed ? b1 / b2 : 0.0;
    const double slowest = std::max(sigma, b1);
    horizon = slowest > 0.0 ? static_cast<int>(std::ceil(std::log(1e-9) / std::log(slowest))) : 1;
    b1k = powers(b1);
    b2k = powers(b2);
    rhok = powers(rho);
    sigmak = powers(sigma);
    b2h = powers(std::sqrt(b2));
  }

  // Row of W values with its [m W][v W] state, current through iteration a, made current through
  // iteration b > a as if its gradient had been zero since.
  void row(float* p, float* m, float* v, int W, int a, int b) const;
};

// The catch-up tables for rows owed steps before `iteration` (extends the per-iteration tables).
Catchup make_catchup(const TrainConfig& config, std::vector<std::array<double, 2>>& tails,
                     std::vector<std::array<float, 2>>& steps, int iteration);

// Brings the row of every owned entry current through iteration `target` in each table of its level.
void catch_up_rows(const Catchup& cu, const OwnEntries& list, const uint32_t* rows, const RowTable* tables,
                   int n_tables, int32_t* last, int target);

// Brings rows [begin, end) current through iteration `target`.
void catch_up_range(const Catchup& cu, size_t begin, size_t end, const RowTable* tables, int n_tables,
                    int32_t* last, int target);

}  // namespace dnmap::optim
