// Shared helpers for the distance tests: random walks and plain full-matrix
// reference implementations written straight from the definitions (double
// precision, no bands tricks, no abandoning).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include "engine/distance/band.h"
#include "engine/distance/distance.h"

namespace mocapdb::distance::testing {

struct OwnedSeq {
  std::vector<float> data;
  uint32_t frames = 0, dims = 0;
  SeqView view() const { return SeqView{data.data(), frames, dims}; }
};

// A Gaussian random walk: frame t = frame t-1 + N(0, step^2) per dim.
inline OwnedSeq random_walk(std::mt19937_64& rng, uint32_t frames, uint32_t dims, double step = 0.3) {
  std::normal_distribution<double> noise(0.0, step), start(0.0, 1.0);
  OwnedSeq s{std::vector<float>(static_cast<size_t>(frames) * dims), frames, dims};
  for (uint32_t k = 0; k < dims; ++k) {
    double x = start(rng);
    for (uint32_t t = 0; t < frames; ++t) {
      x += noise(rng);
      s.data[static_cast<size_t>(t) * dims + k] = static_cast<float>(x);
    }
  }
  return s;
}

// A time-warped, slightly perturbed copy of s: each frame is dropped,
// kept or repeated at random, then N(0, noise^2) is added per value. Triples
// built by warping one walk are nearly degenerate for elastic distances,
// which is where triangle violations would show.
inline OwnedSeq warp(std::mt19937_64& rng, const OwnedSeq& s, double noise) {
  std::uniform_int_distribution<int> copies(0, 2);
  std::normal_distribution<double> jitter(0.0, noise);
  OwnedSeq out{{}, 0, s.dims};
  for (uint32_t t = 0; t < s.frames; ++t) {
    int c = copies(rng);
    if (out.frames == 0 && t + 1 == s.frames) c = std::max(c, 1);  // never empty
    for (int r = 0; r < c; ++r) {
      for (uint32_t k = 0; k < s.dims; ++k) {
        out.data.push_back(static_cast<float>(s.data[static_cast<size_t>(t) * s.dims + k] + jitter(rng)));
      }
      ++out.frames;
    }
  }
  return out;
}

inline double frame_sq(SeqView a, uint32_t i, SeqView b, uint32_t j) {
  double s = 0;
  for (uint32_t k = 0; k < a.dims; ++k) {
    const double t = double{a.frame(i)[k]} - double{b.frame(j)[k]};
    s += t * t;
  }
  return s;
}

inline double frame_norm(SeqView a, uint32_t i) {
  double s = 0;
  for (uint32_t k = 0; k < a.dims; ++k) s += double{a.frame(i)[k]} * a.frame(i)[k];
  return std::sqrt(s);
}

// The band rule of distance.h, restated in floating point: normalised times
// i/p and j/q within `band`, or the cell within half a step of the diagonal.
inline bool reference_in_band(uint32_t i, uint32_t j, uint32_t n, uint32_t m, double band) {
  const double p = n - 1.0, q = m - 1.0;
  const double gap = std::fabs(i * q - j * p);
  return 2 * gap <= std::max(std::floor(2 * band * p * q), std::max(p, q));
}

// Full-matrix DTW, sqrt of the squared-Euclidean path sum.
inline double reference_dtw(SeqView a, SeqView b, double band) {
  const uint32_t n = a.frames, m = b.frames;
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> D(static_cast<size_t>(n) * m, inf);
  auto at = [&](uint32_t i, uint32_t j) -> double& { return D[static_cast<size_t>(i) * m + j]; };
  for (uint32_t i = 0; i < n; ++i) {
    for (uint32_t j = 0; j < m; ++j) {
      if (!reference_in_band(i, j, n, m, band)) continue;
      double best = (i == 0 && j == 0) ? 0.0 : inf;
      if (i > 0) best = std::min(best, at(i - 1, j));
      if (j > 0) best = std::min(best, at(i, j - 1));
      if (i > 0 && j > 0) best = std::min(best, at(i - 1, j - 1));
      at(i, j) = best + frame_sq(a, i, b, j);
    }
  }
  return std::sqrt(at(n - 1, m - 1));
}

// Full-matrix ERP with gap g = 0 and Euclidean frame cost.
// band >= 0: only the cells (i - 1, j - 1) inside distance::Band's rule are
// matched or entered (the gap-only row and column stay open).
inline double reference_erp(SeqView a, SeqView b, double band = -1) {
  const uint32_t n = a.frames, m = b.frames;
  const Band rule(n, m, band < 0 ? 1.0 : band);
  std::vector<std::vector<double>> D(n + 1, std::vector<double>(m + 1, 0.0));
  for (uint32_t i = 1; i <= n; ++i) D[i][0] = D[i - 1][0] + frame_norm(a, i - 1);
  for (uint32_t j = 1; j <= m; ++j) D[0][j] = D[0][j - 1] + frame_norm(b, j - 1);
  for (uint32_t i = 1; i <= n; ++i) {
    for (uint32_t j = 1; j <= m; ++j) {
      D[i][j] = band >= 0 && !rule.contains(i - 1, j - 1)
                    ? std::numeric_limits<double>::infinity()
                    : std::min({D[i - 1][j - 1] + std::sqrt(frame_sq(a, i - 1, b, j - 1)),
                                D[i - 1][j] + frame_norm(a, i - 1), D[i][j - 1] + frame_norm(b, j - 1)});
    }
  }
  return D[n][m];
}

// Full-matrix TWED (Marteau 2009) with time stamps 1..n, a zero frame at time 0.
inline double reference_twed(SeqView a, SeqView b, double nu, double lambda) {
  const uint32_t n = a.frames, m = b.frames, d = a.dims;
  std::vector<double> za(d, 0.0);
  auto fa = [&](uint32_t i, uint32_t k) { return i == 0 ? 0.0 : double{a.frame(i - 1)[k]}; };
  auto fb = [&](uint32_t j, uint32_t k) { return j == 0 ? 0.0 : double{b.frame(j - 1)[k]}; };
  auto dist = [&](auto f, uint32_t x, auto g, uint32_t y) {
    double s = 0;
    for (uint32_t k = 0; k < d; ++k) s += (f(x, k) - g(y, k)) * (f(x, k) - g(y, k));
    return std::sqrt(s);
  };
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<std::vector<double>> D(n + 1, std::vector<double>(m + 1, inf));
  D[0][0] = 0;
  for (uint32_t i = 1; i <= n; ++i) {
    for (uint32_t j = 1; j <= m; ++j) {
      const double match = D[i - 1][j - 1] + dist(fa, i, fb, j) + dist(fa, i - 1, fb, j - 1) +
                           nu * (std::fabs(double(i) - j) + std::fabs(double(i) - 1 - (double(j) - 1)));
      const double del_a = D[i - 1][j] + dist(fa, i, fa, i - 1) + nu * 1.0 + lambda;
      const double del_b = D[i][j - 1] + dist(fb, j, fb, j - 1) + nu * 1.0 + lambda;
      D[i][j] = std::min({match, del_a, del_b});
    }
  }
  return D[n][m];
}

inline bool close(double x, double y, double rel = 1e-5) {
  return std::fabs(x - y) <= rel * std::max({1.0, std::fabs(x), std::fabs(y)});
}

}  // namespace mocapdb::distance::testing
