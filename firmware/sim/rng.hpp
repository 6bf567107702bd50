// Fast, reproducible random numbers for the simulator's noise. Each frame
// gets its own generator seeded from (scene seed, frame index), so a frame's
// noise does not depend on which thread renders it or in what order.
#pragma once

#include <cmath>
#include <cstdint>
#include <numbers>
#include <span>

namespace pmd::sim {

// SplitMix64 (Steele, Lea, Flood 2014): used to expand seeds.
inline std::uint64_t splitmix64(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

// The seed of frame `index` of a scene seeded with `seed`.
inline std::uint64_t frame_seed(std::uint64_t seed, std::uint64_t index) {
  std::uint64_t s = seed;
  const std::uint64_t a = splitmix64(s);
  std::uint64_t t = a ^ (index * 0xD1B54A32D192ED03ULL);
  return splitmix64(t);
}

// Ziggurat tables for the standard normal (Marsaglia & Tsang 2000, in
// Doornik's 2005 form with independent layer and position bits), 128 layers.
struct ZigguratTables {
  static constexpr int kLayers = 128;
  static constexpr double kR = 3.442619855899;         // start of the tail
  static constexpr double kV = 9.91256303526217e-3;    // area of each layer
  double x[kLayers + 1];
  double ratio[kLayers];  // x[i+1] / x[i]
  ZigguratTables() {
    double f = std::exp(-0.5 * kR * kR);
    x[0] = kV / f;  // the bottom layer includes the tail
    x[1] = kR;
    x[kLayers] = 0;
    for (int i = 2; i < kLayers; ++i) {
      x[i] = std::sqrt(-2.0 * std::log(kV / x[i - 1] + f));
      f = std::exp(-0.5 * x[i] * x[i]);
    }
    for (int i = 0; i < kLayers; ++i) ratio[i] = x[i + 1] / x[i];
  }
  static const ZigguratTables& get() {
    static const ZigguratTables t;
    return t;
  }
};

// xoshiro256++ (Blackman, Vigna 2019) with Ziggurat and Box-Muller normals.
class Rng {
 public:
  explicit Rng(std::uint64_t seed) : zig_(ZigguratTables::get()) {
    std::uint64_t s = seed;
    for (auto& w : s_) w = splitmix64(s);
  }

  std::uint64_t next() { return step(s_[0], s_[1], s_[2], s_[3]); }

  // Uniform in [0, 1) with 53 random bits.
  double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }

  // A standard normal deviate by the Ziggurat method: one 64-bit draw in
  // about 99 % of the calls (top 53 bits: position, low 7 bits: layer).
  double normal() { return normal_from(next()); }

  // out.size() standard normal deviates: the same numbers, in the same
  // order, as that many calls of normal(). The generator's state stays in
  // locals (registers) on the fast path, where a call per deviate would keep
  // it in memory: the renderer draws one deviate per pixel.
  void normals(std::span<double> out) {
    std::uint64_t a = s_[0], b = s_[1], c = s_[2], d = s_[3];
    for (double& z : out) {
      const std::uint64_t bits = step(a, b, c, d);
      const Layer l = layer(bits);
      if (std::abs(l.u) < zig_.ratio[l.i]) {
        z = l.u * zig_.x[l.i];
        continue;
      }
      s_[0] = a, s_[1] = b, s_[2] = c, s_[3] = d;
      z = normal_from(bits);  // rare: the tail, the wedge test or a new draw
      a = s_[0], b = s_[1], c = s_[2], d = s_[3];
    }
    s_[0] = a, s_[1] = b, s_[2] = c, s_[3] = d;
  }

  // Two independent standard normal deviates (Box-Muller).
  void normal_pair(double& z0, double& z1) {
    const double u1 = 1.0 - uniform();  // (0, 1]: log() finite
    const double u2 = uniform();
    const double r = std::sqrt(-2.0 * std::log(u1));
    const double a = 2.0 * std::numbers::pi * u2;
    z0 = r * std::cos(a);
    z1 = r * std::sin(a);
  }

 private:
  static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  // One xoshiro256++ step on the state (a, b, c, d).
  static std::uint64_t step(std::uint64_t& a, std::uint64_t& b, std::uint64_t& c, std::uint64_t& d) {
    const std::uint64_t result = rotl(a + d, 23) + a;
    const std::uint64_t t = b << 17;
    c ^= a;
    d ^= b;
    b ^= c;
    a ^= d;
    c ^= t;
    d = rotl(d, 45);
    return result;
  }
  // A draw's position u in [-1, 1) (top 53 bits) and layer i (low 7 bits).
  struct Layer {
    double u;
    int i;
  };
  static Layer layer(std::uint64_t bits) {
    return {2.0 * (static_cast<double>(bits >> 11) * 0x1.0p-53) - 1.0, static_cast<int>(bits & 0x7F)};
  }
  // The Ziggurat from the draw `bits` on: accepted inside its layer's
  // rectangle, else the tail (layer 0) or the wedge test, else a new draw.
  double normal_from(std::uint64_t bits) {
    for (;; bits = next()) {
      const auto [u, i] = layer(bits);
      if (std::abs(u) < zig_.ratio[i]) return u * zig_.x[i];
      if (i == 0) return tail(u < 0);
      const double x = u * zig_.x[i];
      const double f0 = std::exp(-0.5 * (zig_.x[i] * zig_.x[i] - x * x));
      const double f1 = std::exp(-0.5 * (zig_.x[i + 1] * zig_.x[i + 1] - x * x));
      if (f1 + uniform() * (f0 - f1) < 1.0) return x;
    }
  }
  // Marsaglia's tail beyond kR.
  double tail(bool negative) {
    double x, y;
    do {
      x = std::log(1.0 - uniform()) / ZigguratTables::kR;
      y = std::log(1.0 - uniform());
    } while (-2.0 * y < x * x);
    return negative ? x - ZigguratTables::kR : ZigguratTables::kR - x;
  }
  const ZigguratTables& zig_;
  std::uint64_t s_[4];
};

}  // namespace pmd::sim
