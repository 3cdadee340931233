// SlipEstimator.estimate (allocator/estimation/estimator.py) in C++.
//
// Same formulas and order of operations as the numpy code; the only differences are
// the summation order inside numpy's matmul/einsum/BLAS calls (round-off).
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <stdexcept>

#include "core.hpp"

namespace pcv {
namespace {

constexpr double kPi = 3.141592653589793;
// subsets whose consensus thresholds the choice evaluates one at a time before it
// evaluates all that are still open (a bound on the scans of the choice)
constexpr int kLazyRounds = 8;

struct Tables {
  std::array<std::array<int, 3>, kTriples> triples{};
  std::array<std::array<bool, kJoints>, kSubsets> masks{};
  std::array<int, kSubsets> sizes{};
  std::array<std::vector<int>, kSubsets> members;  // triples inside each subset
  std::array<double, kSubsets> tier_passed{}, tier_failed{};
  std::array<double, kSubsets> tier_wheels{};  // wheels with a joint left out (subset_order)
  std::array<int, 1 << kJoints> subset_of_bits{};  // subset index by joint bits (-1: M < 4)
  // The subset loop's gathers, fixed by the subset table (not by the frame): all
  // subsets' members one after the other (subset p's from member_start[p], ascending),
  // and per subset, per joint of it (ascending), the rows 3 m + k of the triples' maps
  // that sum to that joint's mean map (k its place in triple m, ascending m): a subset
  // of size M has C(M - 1, 2) of them per joint, laid out [joint][triple].
  std::array<std::uint8_t, 1736> member_list{};  // sum over subsets of C(M, 3)
  std::array<std::uint8_t, 5208> map_rows{};     // sum over subsets of M C(M - 1, 2)
  std::array<int, kSubsets + 1> member_start{}, map_start{};
  std::array<int, kSubsets> per_joint{};  // C(M - 1, 2)
  std::array<int, kSubsets> joint_bits{};  // bit j: joint j in the subset
  // 1 / max(count, 1) by the count of valid triples (an integer: a sum of ones)
  std::array<double, kTriples + 1> inv_count{};

  Tables() {
    int m = 0;
    for (int a = 0; a < kJoints; ++a)
      for (int b = a + 1; b < kJoints; ++b)
        for (int c = b + 1; c < kJoints; ++c) triples[m++] = {a, b, c};
    // itertools.combinations(range(8), size) for size = 8..4, lexicographic
    int p = 0;
    for (int size = kJoints; size >= 4; --size) {
      std::array<int, kJoints> idx{};
      for (int k = 0; k < size; ++k) idx[k] = k;
      while (true) {
        masks[p].fill(false);
        for (int k = 0; k < size; ++k) masks[p][idx[k]] = true;
        sizes[p] = size;
        ++p;
        int k = size - 1;
        while (k >= 0 && idx[k] == kJoints - size + k) --k;
        if (k < 0) break;
        ++idx[k];
        for (int j = k + 1; j < size; ++j) idx[j] = idx[j - 1] + 1;
      }
    }
    if (p != kSubsets) throw std::logic_error("subset table");
    subset_of_bits.fill(-1);
    for (int s = 0; s < kSubsets; ++s) {
      int bits = 0;
      for (int j = 0; j < kJoints; ++j) bits |= masks[s][j] ? 1 << j : 0;
      subset_of_bits[bits] = s;
      joint_bits[s] = bits;
    }
    for (int k = 0; k <= kTriples; ++k) inv_count[k] = 1.0 / std::max(static_cast<double>(k), 1.0);
    for (int s = 0; s < kSubsets; ++s) {
      for (int t = 0; t < kTriples; ++t) {
        const auto& tr = triples[t];
        if (masks[s][tr[0]] && masks[s][tr[1]] && masks[s][tr[2]]) members[s].push_back(t);
      }
      tier_passed[s] = static_cast<double>(kJoints - sizes[s]);
      for (int i = 0; i < kCasters; ++i) tier_wheels[s] += (masks[s][2 * i] && masks[s][2 * i + 1]) ? 0.0 : 1.0;
      tier_failed[s] = sizes[s] == 4 ? 10.0 : 100.0;
    }
    int n_members = 0, n_rows = 0;
    for (int s = 0; s < kSubsets; ++s) {
      member_start[s] = n_members;
      map_start[s] = n_rows;
      for (int t : members[s]) member_list.at(n_members++) = static_cast<std::uint8_t>(t);
      per_joint[s] = (sizes[s] - 1) * (sizes[s] - 2) / 2;
      for (int j = 0; j < kJoints; ++j) {
        if (!masks[s][j]) continue;
        int found = 0;
        for (int t : members[s])
          for (int k = 0; k < 3; ++k)
            if (triples[t][k] == j) {
              map_rows.at(n_rows++) = static_cast<std::uint8_t>(3 * t + k);
              ++found;
            }
        if (found != per_joint[s]) throw std::logic_error("subset map table");
      }
    }
    member_start[kSubsets] = n_members;
    map_start[kSubsets] = n_rows;
    if (n_members != static_cast<int>(member_list.size()) ||
        n_rows != static_cast<int>(map_rows.size()))
      throw std::logic_error("subset gather tables");
  }
};

const Tables& tables() {
  static const Tables t;
  return t;
}

// Two-lane vectors (SSE2's, or what the target has): elementwise the same IEEE
// operations as scalar code, in the same order (no reassociation).
typedef double Pair __attribute__((vector_size(16)));
struct Moments {
  Pair m[3];  // a triple's (1, X_x), (X_y, X_z), (|X|^2, tr cov)
};
struct Map {
  Pair xy, z0;  // a row k of a triple's map A_m: (x, y), (z, 0)
};

// Per subset: s, the sums of its triples' moments (1, X, |X|^2, tr cov) in member
// order. Fixed gathers (the tables), no branches on the data.
void subset_moments(const Tables& tab, const Moments* moments, double (*s)[6]) {
  for (int p = 0; p < kSubsets; ++p) {
    Pair sum[3] = {};
    for (int i = tab.member_start[p]; i < tab.member_start[p + 1]; ++i) {
      const Moments& mo = moments[tab.member_list[i]];
      for (int k = 0; k < 3; ++k) sum[k] += mo.m[k];
    }
    for (int k = 0; k < 3; ++k) {
      s[p][2 * k] = sum[k][0];
      s[p][2 * k + 1] = sum[k][1];
    }
  }
}

// Subset p's squared sums of its triples' maps (maps[3 m + k]: row k of A_m, in
// member order) per joint, summed over its joints in joint order (a
// joint outside the subset would add 0).
double subset_map2(const Tables& tab, const Map* maps, int p) {
  const int n = tab.per_joint[p], end = tab.map_start[p + 1];
  double total = 0.0;
  int i = tab.map_start[p];
  for (; i + n < end; i += 2 * n) {  // two joints at a time: independent sums
    const std::uint8_t* row_a = &tab.map_rows[i];
    const std::uint8_t* row_b = row_a + n;
    Pair a_xy = {}, a_z0 = {}, b_xy = {}, b_z0 = {};
    for (int t = 0; t < n; ++t) {
      const Map& a = maps[row_a[t]];
      const Map& b = maps[row_b[t]];
      a_xy += a.xy;
      a_z0 += a.z0;
      b_xy += b.xy;
      b_z0 += b.z0;
    }
    total += a_xy[0] * a_xy[0];
    total += a_xy[1] * a_xy[1];
    total += a_z0[0] * a_z0[0];
    total += b_xy[0] * b_xy[0];
    total += b_xy[1] * b_xy[1];
    total += b_z0[0] * b_z0[0];
  }
  if (i < end) {  // an odd subset size: the last joint
    Pair a_xy = {}, a_z0 = {};
    for (int t = i; t < end; ++t) {
      a_xy += maps[tab.map_rows[t]].xy;
      a_z0 += maps[tab.map_rows[t]].z0;
    }
    total += a_xy[0] * a_xy[0];
    total += a_xy[1] * a_xy[1];
    total += a_z0[0] * a_z0[0];
  }
  return total;
}

// numpy's wrap_angle: pi - mod(pi - a, 2 pi), mod with the sign of the divisor
inline double wrap_angle(double angle) {
  const double b = 2.0 * kPi;
  double mod = std::fmod(kPi - angle, b);
  if (mod != 0.0) {
    if ((b < 0) != (mod < 0)) mod += b;
  } else {
    mod = std::copysign(0.0, b);
  }
  return kPi - mod;
}

// Python's round(x, 12): correctly rounded to 12 decimals (shortest-exact printing of
// the fixed-point decimal, then correctly rounded parsing, as CPython's dtoa does).
inline double py_round12(double x) {
  if (!std::isfinite(x)) return x;
  char buf[512];
  auto res = std::to_chars(buf, buf + sizeof buf, x, std::chars_format::fixed, 12);
  if (res.ec != std::errc()) return x;
  double y = x;
  std::from_chars(buf, res.ptr, y);
  return y;
}

}  // namespace

void integrate_pose(double* pose, const double* twist, double dt) {
  const double vx = twist[0], vy = twist[1], wz = twist[2];
  const double heading = pose[2] + 0.5 * wz * dt;
  const double c = std::cos(heading), s = std::sin(heading);
  pose[0] += (c * vx - s * vy) * dt;
  pose[1] += (s * vx + c * vy) * dt;
  pose[2] += wz * dt;
}

const std::array<std::array<bool, kJoints>, kSubsets>& Estimator::subset_masks() {
  return tables().masks;
}
const std::array<std::array<int, 3>, kTriples>& Estimator::triples() { return tables().triples; }

Estimator::Estimator(const VehicleParams& vehicle, const EstimatorParams& params, const double* pose)
    : kin_(vehicle), params_(params) {
  if (params.window < 0 || params.window > kMaxWindow)
    throw std::invalid_argument("window: must be an integer in [0, 10000]");
  to_scaled_[0] = 1.0;
  to_scaled_[1] = 1.0;
  to_scaled_[2] = params.length_scale;
  min_volume2_ = params.min_volume * params.min_volume;
  consensus2_ = params.consensus_factor * params.consensus_factor;
  if (params.window == 0 && !(params.window_time > 0.0))
    throw std::invalid_argument("window_time: must be > 0 when window is 0");
  const int rows = params.window > 0 ? params.window : 64;  // set in time: grows
  pos_.init(kJoints + 1, rows + 2);  // a frame window never grows
  jacs_.init(24, rows);
  tables();
  reset(pose);
}

void Estimator::reset(const double* pose) {
  set_pose(pose);
  pos_.head = pos_.n = jacs_.head = jacs_.n = 0;
  std::fill(jac_sum_, jac_sum_ + 24, 0.0);
  span_ = 0.0;
  std::fill(held_, held_ + kJoints, false);
  std::fill(distrusted_, distrusted_ + kJoints, false);
  std::fill(agreed_, agreed_ + kJoints, 0.0);
  std::fill(drift_, drift_ + kJoints, 0.0);
  std::fill(factor_, factor_ + kCasters, 1.0);
  std::fill(clean_, clean_ + kCasters, HUGE_VAL);
  std::fill(feedforward_rates_, feedforward_rates_ + kJoints, 0.0);
}

void Estimator::distrust(const bool* wheels) {
  for (int j = 0; j < kJoints; ++j) distrusted_[j] = wheels[j / 2];
}

// SlipEstimator._hold: a joint left out of a passing subset with a windowed excess rate
// beyond hold_gate times its rate noise is held; a held one accumulates its excess into
// an angle discrepancy, restarts its agreement when that exceeds hold_gate times the
// discrepancy's noise and is released after hold_time (times its wheel's factor) of
// agreement (or when the subset takes it back). Then SlipEstimator._grow: a wheel held
// again sooner after its release than its hold lasts has its factor multiplied by
// hold_growth (at most hold_cap) while at most kMaxHeld joints are held; each stretch
// of a hold's length without a hold divides it by hold_growth (at least 1).
void Estimator::hold(const std::array<bool, kJoints>& subset, const double* excess,
                     const double* noise, double dt, bool consensus) {
  const double floor = params_.rate_noise_floor;
  const double gate2 = params_.hold_gate * params_.hold_gate;
  const bool growth = params_.hold_growth != 1.0;
  bool before[kCasters];
  for (int i = 0; i < kCasters; ++i) before[i] = held_[2 * i] || held_[2 * i + 1];
  for (int j = 0; j < kJoints; ++j) {
    const bool out = !subset[j];
    const bool going = out && held_[j];
    bool released = false, broke = false;
    if (going) {
      drift_[j] += excess[j] * dt;
      agreed_[j] += dt;
      const double a = params_.angle_noise[j];
      const double fa = floor * agreed_[j];
      const double limit = 4.0 * (a * a) + fa * fa;
      broke = drift_[j] * drift_[j] > gate2 * limit;
      const double hold_time = growth ? params_.hold_time * factor_[j / 2] : params_.hold_time;
      released = !broke && agreed_[j] >= hold_time;
    }
    const bool starts =
        consensus && out && !held_[j] && excess[j] * excess[j] > gate2 * noise[j] * noise[j];
    if (broke || released || !out || starts) drift_[j] = agreed_[j] = 0.0;
    held_[j] = (going && !released) || starts;
  }
  if (!growth) return;
  int n_held = 0;
  for (int j = 0; j < kJoints; ++j) n_held += held_[j] ? 1 : 0;
  for (int i = 0; i < kCasters; ++i) {
    const bool now = held_[2 * i] || held_[2 * i + 1];
    const double length = params_.hold_time * factor_[i];  // [s] the wheel's current hold
    if (now && !before[i]) {
      if (clean_[i] < length && n_held <= kMaxHeld)
        factor_[i] = std::min(factor_[i] * params_.hold_growth, params_.hold_cap);
    } else if (!now && before[i]) {
      clean_[i] = 0.0;  // released: the clock restarts
    } else if (!now) {
      clean_[i] += dt;
      if (clean_[i] >= length && factor_[i] > 1.0) {
        factor_[i] = std::max(factor_[i] / params_.hold_growth, 1.0);
        clean_[i] = 0.0;
      }
    }
  }
}

void Estimator::set_pose(const double* pose) { std::copy(pose, pose + 3, pose_); }

void Estimator::Ring::init(int row_width, int rows) {
  width = row_width;
  capacity = rows;
  head = n = 0;
  data.assign(static_cast<size_t>(rows) * width, 0.0);
}

double* Estimator::Ring::push() {
  if (n == capacity) {  // grow: copy the rows in order to a twice larger buffer
    std::vector<double> grown(static_cast<size_t>(2 * capacity) * width);
    for (int i = 0; i < n; ++i) std::copy(at(i), at(i) + width, &grown[static_cast<size_t>(i) * width]);
    data.swap(grown);
    capacity *= 2;
    head = 0;
  }
  ++n;
  return at(n - 1);
}

void Estimator::noise(double span, double* noise, double* scale) const {
  const double floor2 = params_.rate_noise_floor * params_.rate_noise_floor;
  const double span2 = span * span;
  for (int j = 0; j < kJoints; ++j) {
    const double a = params_.angle_noise[j];
    noise[j] = std::sqrt(2.0 * (a * a) / span2 + floor2);
    for (int c = 0; c < 3; ++c) scale[3 * j + c] = 1.0 / (noise[j] * to_scaled_[c]);
  }
}

// SlipEstimator._solve: normal equations in z by cofactors; if singular, the least
// squares on all rows (numpy's lstsq; those are C's 8 rows, of full column rank, so
// their normal equations give the same solution); zeros if that is singular too.
bool Estimator::solve_twist(const double* normal, const double* rhs, const double* rows,
                            const double* rates, double* twist) const {
  bool ok = solve3(normal, rhs, twist);
  if (!ok) {
    double n2[9] = {0}, r2[3] = {0};
    for (int j = 0; j < kJoints; ++j)
      for (int a = 0; a < 3; ++a) {
        r2[a] += rows[3 * j + a] * rates[j];
        for (int b = 0; b < 3; ++b) n2[3 * a + b] += rows[3 * j + a] * rows[3 * j + b];
      }
    ok = solve3(n2, r2, twist);
    if (!ok) twist[0] = twist[1] = twist[2] = 0.0;
  }
  for (int c = 0; c < 3; ++c) twist[c] /= to_scaled_[c];
  return ok;
}

void Estimator::estimate(const double* q, const double* qdot, double dt, bool integrate,
                         EstimateOut& out) {
  const Tables& tab = tables();
  const EstimatorParams& cfg = params_;
  double steer[kCasters];
  for (int i = 0; i < kCasters; ++i) steer[i] = q[2 * i + 1];
  double* jac = out.jacobian;
  kin_.jacobian(steer, jac);

  // -- the window (SlipEstimator._windowed) --
  double jac_window_buf[24], rates_window_buf[kJoints];
  const double* jac_window = jac;
  const double* rates_window = qdot;
  double span = dt;
  if (cfg.window != 1) {
    const int limit = cfg.window > 0 ? cfg.window : kMaxWindow;
    if (jacs_.n == limit) {  // the oldest C leaves the sum
      const double* oldest = jacs_.at(0);
      for (int k = 0; k < 24; ++k) jac_sum_[k] -= oldest[k];
      jacs_.pop();
    }
    std::copy(jac, jac + 24, jacs_.push());
    for (int k = 0; k < 24; ++k) jac_sum_[k] += jac[k];
    {
      double* row = pos_.push();
      std::copy(q, q + kJoints, row);
      row[kJoints] = dt;
    }
    if (pos_.n >= 2) {
      span_ += dt;
      while (pos_.n > limit + 1 ||
             (cfg.window == 0 && pos_.n > 2 && span_ - pos_.at(1)[kJoints] >= cfg.window_time)) {
        pos_.pop();
        span_ -= pos_.at(0)[kJoints];  // the interval that left the window
        while (jacs_.n > pos_.n - 1) {
          const double* oldest = jacs_.at(0);
          for (int k = 0; k < 24; ++k) jac_sum_[k] -= oldest[k];
          jacs_.pop();
        }
      }
        span = py_round12(span_);
      const double* first = pos_.at(0);
      const double count = static_cast<double>(jacs_.n);
      for (int k = 0; k < 24; ++k) jac_window_buf[k] = jac_sum_[k] / count;
      for (int j = 0; j < kJoints; ++j) rates_window_buf[j] = wrap_angle(q[j] - first[j]) / span;
      jac_window = jac_window_buf;
      rates_window = rates_window_buf;
    }
  }

  {
    const double* rates = cfg.smooth_rates ? rates_window : qdot;
    std::copy(rates, rates + kJoints, feedforward_rates_);
  }

  // -- noise-weighted rows and rates over the window --
  double noise_w[kJoints], scale_w[24], rows[24], rates[kJoints];
  noise(span, noise_w, scale_w);
  for (int k = 0; k < 24; ++k) rows[k] = jac_window[k] * scale_w[k];
  for (int j = 0; j < kJoints; ++j) rates[j] = rates_window[j] / noise_w[j];

  // -- eq. (15) per triple by cofactors: moments (1, X, |X|^2, tr cov) --
  // and per triple its map A_m = dX_m/dy at its joints: maps[3 m + k] = cof[k] / det,
  // (x, y) and (z, 0) as pairs (two-lane vectors: elementwise the same IEEE operations
  // as the scalar code, in the same order)
  Moments moments[kTriples];
  Map maps[3 * kTriples];
  for (int m = 0; m < kTriples; ++m) {
    const auto& tr = tab.triples[m];
    const double* r[3] = {rows + 3 * tr[0], rows + 3 * tr[1], rows + 3 * tr[2]};
    double cof[3][3];
    for (int k = 0; k < 3; ++k) {
      const double* a = r[(k + 1) % 3];
      const double* b = r[(k + 2) % 3];
      for (int c = 0; c < 3; ++c) {
        const int c1 = (c + 1) % 3, c2 = (c + 2) % 3;
        cof[k][c] = a[c1] * b[c2] - a[c2] * b[c1];
      }
    }
    const double det = (r[0][0] * cof[0][0] + r[0][1] * cof[0][1]) + r[0][2] * cof[0][2];
    double norm2[3];
    for (int k = 0; k < 3; ++k)
      norm2[k] = (r[k][0] * r[k][0] + r[k][1] * r[k][1]) + r[k][2] * r[k][2];
    const double row_norm2 = (norm2[0] * norm2[1]) * norm2[2];
    const bool valid = det * det >= min_volume2_ * row_norm2;
    const double inv_det = valid ? 1.0 / det : 0.0;
    const double y0 = rates[tr[0]], y1 = rates[tr[1]], y2 = rates[tr[2]];
    double mo[6];
    mo[0] = valid ? 1.0 : 0.0;
    for (int c = 0; c < 3; ++c)
      mo[1 + c] = ((y0 * cof[0][c] + y1 * cof[1][c]) + y2 * cof[2][c]) * inv_det;
    mo[4] = (mo[1] * mo[1] + mo[2] * mo[2]) + mo[3] * mo[3];
    double cof2 = 0.0;
    for (int k = 0; k < 3; ++k)
      for (int c = 0; c < 3; ++c) cof2 += cof[k][c] * cof[k][c];
    mo[5] = cof2 * (inv_det * inv_det);
    for (int k = 0; k < 3; ++k) moments[m].m[k] = Pair{mo[2 * k], mo[2 * k + 1]};
    for (int k = 0; k < 3; ++k) {
      maps[3 * m + k].xy = Pair{cof[k][0] * inv_det, cof[k][1] * inv_det};
      maps[3 * m + k].z0 = Pair{cof[k][2] * inv_det, 0.0};
    }
  }

  // -- eq. (16, 17) per subset, consensus choice of M --
  // The variances of all subsets, but their noise-only expected variances (the
  // consensus threshold, eq. N2-N3 of docs/estimator.md: per joint sums of the triples'
  // maps, 3x the work of the variances) only where the choice needs them. A subset
  // fails for sure if its variance exceeds k^2 times the threshold's first term; its
  // score (tier + rank) is the lower of two values while it is not known whether it
  // passes. The first minimum of the scores (np.argmin) is the subset of the lowest
  // possible score (first index) once that score is known: evaluated in that order, a
  // frame needs one threshold or a few (1 on 99.5 % of the paper's closed-loop frames)
  // instead of 163, with the same arithmetic (the same choice, bit for bit).
  double sums[kSubsets][6];
  subset_moments(tab, moments, sums);
  double variance[kSubsets], noise_var[kSubsets], expected[kSubsets], inv_count[kSubsets];
  bool passed[kSubsets], usable[kSubsets], known[kSubsets], evaluated[kSubsets];
  const bool bound_fails = consensus2_ >= 0.0 && consensus2_ < HUGE_VAL;  // k^2 x monotone
  for (int p = 0; p < kSubsets; ++p) {
    const double* s = sums[p];
    inv_count[p] = tab.inv_count[static_cast<int>(s[0])];  // s[0] in [0, 56]
    const double ic = inv_count[p];
    const double mean0 = s[1] * ic, mean1 = s[2] * ic, mean2 = s[3] * ic;
    variance[p] = (s[4] - ((mean0 * mean0 + mean1 * mean1) + mean2 * mean2) * s[0]) * ic;
    noise_var[p] = s[5] * ic;
    usable[p] = s[0] >= 2.0;
    passed[p] = evaluated[p] = false;
    // an unusable subset fails whatever its threshold, and so does one whose variance
    // exceeds k^2 times the noise-only variance without the map term (expected <=
    // noise_var: the map term is >= 0, and rounding is monotone)
    known[p] = !usable[p] || (bound_fails && variance[p] > consensus2_ * noise_var[p]);
  }
  auto evaluate = [&](int p) {  // expected[p], passed[p]
    const double map2 = subset_map2(tab, maps, p);
    expected[p] = noise_var[p] - map2 * (inv_count[p] * inv_count[p]);
    passed[p] = usable[p] && (variance[p] <= consensus2_ * expected[p]);
    known[p] = evaluated[p] = true;
  };
  // the hold applies while at most kMaxHeld joints are held (or distrusted) and the
  // others pass together
  int n_held = 0, held_bits = 0;
  for (int j = 0; j < kJoints; ++j) {
    const bool h = held_[j] || distrusted_[j];
    n_held += h ? 1 : 0;
    held_bits |= h ? 1 << j : 0;
  }
  bool any_held = false;
  if (n_held > 0 && n_held <= kMaxHeld) {
    const int rest = tab.subset_of_bits[((1 << kJoints) - 1) & ~held_bits];
    if (!known[rest]) evaluate(rest);
    any_held = passed[rest];
  }
  const double rank_offset = noise_var[0] + 1e-300;  // [0] is all 8 joints
  // score[p] if it passes / fails (the tier is finite: NaN only by the rank, either way)
  auto score_of = [&](int p, bool pass, double rank) {
    const double passing = params_.wheel_order ? tab.tier_wheels[p] : tab.tier_passed[p];
    double tier = pass ? passing : tab.tier_failed[p] + (usable[p] ? 0.0 : 1e4);
    if (any_held && (tab.joint_bits[p] & held_bits) != 0)  // hysteresis: after the subsets
      tier += pass ? 5.0 : 1.0;                            // without a held joint
    return tier + rank;
  };
  double lowest[kSubsets], rank_of[kSubsets];  // the lowest score possible (exact if known)
  bool candidate[kSubsets];
  for (int p = 0; p < kSubsets; ++p) {
    const double rank = variance[p] / (std::abs(variance[p]) + rank_offset);
    rank_of[p] = rank;
    candidate[p] = !std::isnan(rank);
    const double fails = score_of(p, false, rank);
    if (known[p]) {
      lowest[p] = passed[p] ? score_of(p, true, rank) : fails;
    } else {
      const double passes = score_of(p, true, rank);
      lowest[p] = passes < fails ? passes : fails;
    }
  }
  int best = 0;  // np.argmin: the first minimum; a NaN at [0] stays, elsewhere never wins
  if (candidate[0]) {
    for (int round = 0;; ++round) {
      if (round == kLazyRounds)  // many near their thresholds: all of them, then one scan
        for (int p = 0; p < kSubsets; ++p)
          if (candidate[p] && !known[p]) {
            evaluate(p);
            lowest[p] = score_of(p, passed[p], rank_of[p]);
          }
      int c = 0;
      double c_lowest = lowest[0];
      for (int p = 1; p < kSubsets; ++p)
        if (candidate[p] && lowest[p] < c_lowest) {
          c = p;
          c_lowest = lowest[p];
        }
      // every other subset scores at least its lowest: (score, index) above c's
      if (known[c]) {
        best = c;
        break;
      }
      evaluate(c);
      lowest[c] = score_of(c, passed[c], rank_of[c]);
    }
  }
  if (!evaluated[best]) evaluate(best);  // its expected variance is reported
  const auto& subset = tab.masks[best];

  // -- eq. (18): least squares on the subset and on all joints, current frame --
  double frame_noise[kJoints], frame_scale[24], frame_rows[24], frame_rates[kJoints];
  noise(dt, frame_noise, frame_scale);
  for (int k = 0; k < 24; ++k) frame_rows[k] = jac[k] * frame_scale[k];
  for (int j = 0; j < kJoints; ++j) frame_rates[j] = qdot[j] / frame_noise[j];
  double normal[2][9] = {{0}}, rhs[2][3] = {{0}};
  for (int j = 0; j < kJoints; ++j) {
    const double* fr = frame_rows + 3 * j;
    for (int a = 0; a < 3; ++a) {
      const double ry = fr[a] * frame_rates[j];
      rhs[1][a] += ry;
      if (subset[j]) rhs[0][a] += ry;
      for (int b = 0; b < 3; ++b) {
        const double rr = fr[a] * fr[b];
        normal[1][3 * a + b] += rr;
        if (subset[j]) normal[0][3 * a + b] += rr;
      }
    }
  }
  double twist[3], twist_naive[3], twist_window[3];
  solve_twist(normal[0], rhs[0], frame_rows, frame_rates, twist);
  solve_twist(normal[1], rhs[1], frame_rows, frame_rates, twist_naive);
  if (span == dt) {  // no window: the slip is the current frame's
    jac_window = jac;
    rates_window = qdot;
    std::copy(twist, twist + 3, twist_window);
  } else {
    double n_w[9] = {0}, r_w[3] = {0};
    for (int j = 0; j < kJoints; ++j) {
      if (!subset[j]) continue;
      const double* rw = rows + 3 * j;
      for (int a = 0; a < 3; ++a) {
        r_w[a] += rw[a] * rates[j];
        for (int b = 0; b < 3; ++b) n_w[3 * a + b] += rw[a] * rw[b];
      }
    }
    solve_twist(n_w, r_w, rows, rates, twist_window);
    // an encoder glitch: a subset joint's current rate off the frame's twist
    double worst = -1.0;
    for (int j = 0; j < kJoints; ++j) {
      if (!subset[j]) continue;
      const double* c = jac + 3 * j;
      const double pred = (c[0] * twist[0] + c[1] * twist[1]) + c[2] * twist[2];
      worst = std::max(worst, std::abs(qdot[j] - pred) / frame_noise[j]);
    }
    if (worst > cfg.spike_gate) std::copy(twist_window, twist_window + 3, twist);
  }
  for (int j = 0; j < kJoints; ++j) {
    const double* c = jac_window + 3 * j;
    const double predicted = (c[0] * twist_window[0] + c[1] * twist_window[1]) + c[2] * twist_window[2];
    const double ratio = (rates_window[j] - predicted) / std::max(std::abs(predicted), cfg.slip_floor[j]);
    out.slip[j] = std::min(std::max(ratio, -cfg.slip_max), cfg.slip_max);
  }
  if (cfg.hold_time > 0.0) {
    double excess[kJoints];
    for (int j = 0; j < kJoints; ++j) {
      const double* c = jac_window + 3 * j;
      excess[j] = rates_window[j] - ((c[0] * twist_window[0] + c[1] * twist_window[1]) + c[2] * twist_window[2]);
    }
    hold(subset, excess, noise_w, dt, passed[best]);
  }
  if (integrate) integrate_pose(pose_, twist, dt);
  for (int c = 0; c < 3; ++c) {
    out.twist[c] = twist[c];
    out.twist_naive[c] = twist_naive[c];
    out.pose[c] = pose_[c];
  }
  for (int j = 0; j < kJoints; ++j) {
    out.subset[j] = subset[j];
    const double* c = jac + 3 * j;
    out.joint_rate_pred[j] = (c[0] * twist[0] + c[1] * twist[1]) + c[2] * twist[2];
  }
  out.variance = variance[best];
  out.noise_variance = expected[best];
  out.consensus = passed[best];
  out.subset_index = best;
}

}  // namespace pcv
