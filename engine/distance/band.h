// The DTW band rule of distance.h as integer row windows. Internal.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace mocapdb::distance {

// For a of n rows and b of m columns: row i may use columns [lo(i), hi(i)].
// Windows are non-empty and lo/hi never decrease with i; lo(0) = 0 and
// hi(n-1) = m-1. Transposing (rows <-> columns) gives the same cell set.
class Band {
 public:
  Band(uint32_t n, uint32_t m, double band) : p_(int64_t{n} - 1), q_(int64_t{m} - 1) {
    const double scaled = 2.0 * std::max(0.0, band) * static_cast<double>(p_) * static_cast<double>(q_);
    // Saturate: above 2*p*q every cell is inside anyway.
    const double cap = 2.0 * static_cast<double>(p_) * static_cast<double>(q_);
    const int64_t banded = static_cast<int64_t>(std::floor(std::min(scaled, cap)));
    r2_ = std::max(banded, std::max(p_, q_));
  }
  uint32_t lo(uint32_t i) const {
    if (p_ == 0) return 0;
    return static_cast<uint32_t>(std::max<int64_t>(0, ceil_div(2 * int64_t{i} * q_ - r2_, 2 * p_)));
  }
  uint32_t hi(uint32_t i) const {
    if (p_ == 0) return static_cast<uint32_t>(q_);
    return static_cast<uint32_t>(std::min<int64_t>(q_, floor_div(2 * int64_t{i} * q_ + r2_, 2 * p_)));
  }
  int64_t p() const { return p_; }
  int64_t q() const { return q_; }
  int64_t r2() const { return r2_; }
  static int64_t floor_div(int64_t x, int64_t y) {  // y > 0
    return x >= 0 ? x / y : -((-x + y - 1) / y);
  }
  // True when cell (i, j) is inside the band (the definition, for tests).
  bool contains(uint32_t i, uint32_t j) const {
    const int64_t diff = int64_t{i} * q_ - int64_t{j} * p_;
    return 2 * (diff < 0 ? -diff : diff) <= r2_;
  }

 private:
  static int64_t ceil_div(int64_t x, int64_t y) { return -floor_div(-x, y); }
  int64_t p_, q_, r2_;
};

// floor((start + t * step) / den) for t = 0, 1, ... without a division per
// step (the windows are needed once per DP row, where a 64-bit division
// would cost as much as several cells).
class StepDivider {
 public:
  StepDivider(int64_t start, int64_t step, int64_t den)
      : den_(den), quot_step_(step / den), rem_step_(step % den) {
    quot_ = Band::floor_div(start, den);
    rem_ = start - quot_ * den;
  }
  int64_t value() const { return quot_; }
  void next() {
    quot_ += quot_step_;
    rem_ += rem_step_;
    if (rem_ >= den_) {
      rem_ -= den_;
      ++quot_;
    }
  }

 private:
  int64_t den_, quot_step_, rem_step_, quot_ = 0, rem_ = 0;
};

// The rows of a Band in order: lo()/hi() of the current row, next() moves on.
class BandRows {
 public:
  explicit BandRows(const Band& b)
      : q_(b.q()),
        single_(b.p() == 0),
        lo_(-b.r2() + 2 * std::max<int64_t>(b.p(), 1) - 1, 2 * b.q(), 2 * std::max<int64_t>(b.p(), 1)),
        hi_(b.r2(), 2 * b.q(), 2 * std::max<int64_t>(b.p(), 1)) {}
  uint32_t lo() const { return single_ ? 0 : static_cast<uint32_t>(std::max<int64_t>(0, lo_.value())); }
  uint32_t hi() const { return single_ ? static_cast<uint32_t>(q_) : static_cast<uint32_t>(std::min(q_, hi_.value())); }
  void next() {
    lo_.next();
    hi_.next();
  }

 private:
  int64_t q_;
  bool single_;
  StepDivider lo_, hi_;  // ceil((2iq - r2) / 2p) as floor((2iq - r2 + 2p - 1) / 2p)
};

}  // namespace mocapdb::distance
