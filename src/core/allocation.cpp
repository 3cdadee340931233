// The pinv allocation with its null-space step (allocator/allocation/pinv.py and the pinv
// path of allocator/allocation/allocator.py) and the QP build (allocator/allocation/
// problem.py) with DaqpBackend's array layout (allocator/allocation/backends.py).
#include <algorithm>
#include <cfloat>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "core.hpp"

namespace pcv {
namespace {

constexpr double kPi = 3.141592653589793;
constexpr double kWrenchCap = 1e9;  // allocator.allocation.allocator.WRENCH_CAP
constexpr double kSlipCap = 1e6;    // SLIP_CAP
constexpr double kSlipping = 0.05;  // pinv.SLIPPING
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNoLower = -1e30;  // DaqpBackend's lower bound of the inequality rows

// numpy's maximum/minimum: NaN propagates
inline double np_max(double a, double b) { return (std::isnan(a) || a >= b) ? a : b; }
inline double np_min(double a, double b) { return (std::isnan(a) || a <= b) ? a : b; }
inline double nan_to_num(double x) {
  if (std::isnan(x)) return 0.0;
  if (x == kInf) return DBL_MAX;
  if (x == -kInf) return -DBL_MAX;
  return x;
}
inline double clip(double x, double lo, double hi) { return np_min(np_max(x, lo), hi); }
inline double sign(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : x); }
inline double dot(const double* a, const double* b, int n) {
  double s = 0.0;
  for (int k = 0; k < n; ++k) s += a[k] * b[k];
  return s;
}

// linalg.solve_normal: (C^T C)^-1 rhs; zeros where C^T C is singular (C of this vehicle
// always has full column rank: each caster's two rows span the plane)
void solve_normal(const double* jac, const double* rhs, double* x) {
  double n[9] = {0};
  for (int j = 0; j < kJoints; ++j)
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) n[3 * a + b] += jac[3 * j + a] * jac[3 * j + b];
  if (!solve3(n, rhs, x)) x[0] = x[1] = x[2] = 0.0;
}

// jac @ x for C (8, 3)
inline void apply(const double* jac, const double* x, double* out) {
  for (int j = 0; j < kJoints; ++j) out[j] = dot(jac + 3 * j, x, 3);
}

// pinv.saturate; returns whether alpha < 1 (or the input was not finite)
bool saturate(const double* torques, const double* feedforward, const double* limits, double* out) {
  bool inside = true;
  for (int j = 0; j < kJoints; ++j) {
    out[j] = torques[j] + feedforward[j];
    if (!(std::abs(out[j]) <= limits[j])) inside = false;
  }
  if (inside) return false;
  double ff[kJoints];
  bool finite = true;
  for (int j = 0; j < kJoints; ++j) {
    ff[j] = nan_to_num(feedforward[j]);
    if (!std::isfinite(torques[j])) finite = false;
  }
  if (!finite) {
    for (int j = 0; j < kJoints; ++j) out[j] = clip(ff[j], -limits[j], limits[j]);
    return true;
  }
  double alpha = kInf;
  for (int j = 0; j < kJoints; ++j) {
    if (torques[j] == 0.0) continue;
    const double headroom = np_max(limits[j] - sign(torques[j]) * ff[j], 0.0);
    alpha = np_min(alpha, headroom / std::abs(torques[j]));
  }
  alpha = std::min(1.0, alpha);
  for (int j = 0; j < kJoints; ++j) out[j] = clip(alpha * torques[j] + ff[j], -limits[j], limits[j]);
  return true;
}

}  // namespace

bool sanitize(const double* wrench_in, const double* slip_in, const double* feedforward_in,
              double* wrench, double* slip, double* ff) {
  std::copy(wrench_in, wrench_in + 3, wrench);
  std::copy(slip_in, slip_in + kJoints, slip);
  std::copy(feedforward_in, feedforward_in + kJoints, ff);
  bool finite = true;
  if (!(dot(wrench, wrench, 3) <= kWrenchCap * kWrenchCap)) {
    double peak = 0.0;
    for (int a = 0; a < 3; ++a) peak = np_max(peak, std::abs(wrench[a]));
    if (std::isfinite(peak)) {
      const double factor = kWrenchCap / peak;
      for (int a = 0; a < 3; ++a) wrench[a] *= factor;
    } else {
      finite = false;
      wrench[0] = wrench[1] = wrench[2] = 0.0;
    }
  }
  if (!(dot(slip, slip, kJoints) <= kSlipCap * kSlipCap))
    for (int j = 0; j < kJoints; ++j) slip[j] = clip(nan_to_num(slip[j]), -kSlipCap, kSlipCap);
  if (!std::isfinite(dot(ff, ff, kJoints))) {
    bool all_finite = true;
    for (int j = 0; j < kJoints; ++j) all_finite = all_finite && std::isfinite(ff[j]);
    if (!all_finite)
      for (int j = 0; j < kJoints; ++j) ff[j] = nan_to_num(ff[j]);  // NaN -> 0, +-inf -> +-largest
  }
  return finite;
}

double residual(const double* jac, const double* torques, const double* feedforward,
                const double* wrench) {
  double allocated[kJoints];
  for (int j = 0; j < kJoints; ++j) allocated[j] = torques[j] - feedforward[j];
  double sum = 0.0;
  for (int a = 0; a < 3; ++a) {
    double delivered = 0.0;
    for (int j = 0; j < kJoints; ++j) delivered += jac[3 * j + a] * allocated[j];
    const double error = delivered - wrench[a];
    sum += error * error;
  }
  return std::sqrt(sum);
}

void remember(const double* torques, const double* feedforward, const double* limits, double* prev) {
  double smallest = limits[0];
  for (int j = 1; j < kJoints; ++j) smallest = std::min(smallest, limits[j]);
  const double bound = (2.0 * smallest) * (2.0 * smallest);
  for (int j = 0; j < kJoints; ++j) prev[j] = torques[j] - feedforward[j];
  if (!(dot(prev, prev, kJoints) <= bound))
    for (int j = 0; j < kJoints; ++j) prev[j] = clip(prev[j], -2.0 * limits[j], 2.0 * limits[j]);
}

void clip_torques(const double* x, const double* feedforward, const double* limits, double* torques) {
  for (int j = 0; j < kJoints; ++j) torques[j] = np_min(np_max(x[j] + feedforward[j], -limits[j]), limits[j]);
}

Pinv::Pinv(const VehicleParams& v, double k_roll, double k_steer) {
  if (!(k_roll >= 0.0) || !(k_steer >= 0.0)) throw std::invalid_argument("null_space_gain: must be >= 0");
  for (int j = 0; j < kJoints; ++j) {
    gain_[j] = j % 2 == 0 ? k_roll : k_steer;
    limits_[j] = v.torque_max[j];
  }
  null_space_ = k_roll != 0.0 || k_steer != 0.0;
}

int Pinv::allocate(const double* jac, const double* wrench_in, const double* slip_in,
                   const double* feedforward_in, double* torques) const {
  double wrench[3], slip[kJoints], ff[kJoints];
  const bool problem = !sanitize(wrench_in, slip_in, feedforward_in, wrench, slip, ff);
  if (problem) {  // a non-finite wrench: the feedforward alone
    const double zeros[kJoints] = {0};
    saturate(zeros, ff, limits_.data(), torques);
    return 1;
  }
  double x[3], base[kJoints];
  solve_normal(jac, wrench, x);
  apply(jac, x, base);
  if (null_space_) {
    // null_space_term: raw - C (C^T C)^-1 C^T raw, raw = -gain * slip
    double raw[kJoints], ct_raw[3] = {0, 0, 0}, y[3], back[kJoints], step[kJoints];
    for (int j = 0; j < kJoints; ++j) raw[j] = -gain_[j] * slip[j];
    for (int j = 0; j < kJoints; ++j)
      for (int a = 0; a < 3; ++a) ct_raw[a] += jac[3 * j + a] * raw[j];
    solve_normal(jac, ct_raw, y);
    apply(jac, y, back);
    for (int j = 0; j < kJoints; ++j) step[j] = raw[j] - back[j];
    // limit_null_step: reverse no slipping joint's torque
    bool any = false;
    double alpha = kInf;
    for (int j = 0; j < kJoints; ++j) {
      if (std::abs(slip[j]) > kSlipping && base[j] * step[j] < 0.0) {
        any = true;
        alpha = np_min(alpha, std::abs(base[j]) / std::abs(step[j]));
      }
    }
    if (any) {
      alpha = std::min(1.0, alpha);
      for (double& s : step) s = alpha * s;
    }
    for (int j = 0; j < kJoints; ++j) base[j] = base[j] + step[j];
  }
  return saturate(base, ff, limits_.data(), torques) ? 1 : 0;
}

QpBuilder::QpBuilder(const VehicleParams& v, const QpWeightsParams& w) : w_(w) {
  faces_ = w.friction_faces;
  if (faces_ != 0 && faces_ != 4 && faces_ != 8 && faces_ != 16)
    throw std::invalid_argument("friction_faces: must be 0, 4, 8 or 16");
  n_ineq_ = kCasters * faces_;
  n_eq_ = w.hard_equality ? 3 : 0;
  const double length = v.caster_distance;
  tracking_[0] = w.tracking * 1.0;
  tracking_[1] = w.tracking * 1.0;
  tracking_[2] = w.tracking * (1.0 / (length * length));
  for (int j = 0; j < kJoints; ++j)
    reference_gain_[j] = (j % 2 == 0 ? w.gain_roll : w.gain_steer) * w.null_space_reference;
  G_.assign(static_cast<size_t>(n_ineq_) * kJoints, 0.0);
  if (faces_) {
    for (int k = 0; k < faces_; ++k) {
      const double angle = 2.0 * kPi * k / faces_ + kPi / faces_;
      const double nx = std::cos(angle), ny = std::sin(angle);
      for (int i = 0; i < kCasters; ++i) {
        double* row = &G_[static_cast<size_t>(i * faces_ + k) * kJoints];
        row[2 * i] = nx / v.wheel_radius;
        row[2 * i + 1] = ny / v.caster_offset;
      }
    }
    cone_scale_ = std::cos(kPi / faces_);
  } else {
    cone_scale_ = 1.0;
  }
  for (int j = 0; j < kJoints; ++j) upper_[j] = w.torque_limits ? v.torque_max[j] : kInf;
  reset();
}

void QpBuilder::reset() { std::fill(sigma_, sigma_ + kCasters, 0.0); }

double QpBuilder::violation(const double* x, const double* A, const double* bupper,
                            const double* blower) const {
  // max(0, (x - ub).max(), (lb - x).max(), (G x - h).max(), |A x - b|.max()), numpy's max
  // within each group (NaN propagates), Python's max across them (a NaN group is skipped)
  if (!std::isfinite(dot(x, x, kJoints))) return std::numeric_limits<double>::quiet_NaN();
  double upper = -kInf, lower = -kInf;
  for (int j = 0; j < kJoints; ++j) {
    upper = np_max(upper, x[j] - bupper[j]);
    lower = np_max(lower, blower[j] - x[j]);
  }
  double worst = 0.0;
  if (upper > worst) worst = upper;
  if (lower > worst) worst = lower;
  if (n_ineq_) {
    double rows = -kInf;
    for (int r = 0; r < n_ineq_; ++r) rows = np_max(rows, dot(A + r * kJoints, x, kJoints) - bupper[kJoints + r]);
    if (rows > worst) worst = rows;
  }
  if (n_eq_) {
    double rows = -kInf;
    for (int r = n_ineq_; r < n_ineq_ + n_eq_; ++r)
      rows = np_max(rows, std::abs(dot(A + r * kJoints, x, kJoints) - bupper[kJoints + r]));
    if (rows > worst) worst = rows;
  }
  return worst;
}

void QpBuilder::build(const double* jac, const double* wrench, const double* slip,
                      const double* normal_load, const double* torque_prev,
                      const double* feedforward, double* H, double* f, double* A, double* bupper,
                      double* blower, int32_t* sense) {
  double sigma[kCasters];
  for (int i = 0; i < kCasters; ++i) sigma[i] = std::hypot(slip[2 * i], slip[2 * i + 1]);
  if (w_.slip_memory != 0.0) {
    for (int i = 0; i < kCasters; ++i) sigma[i] = sigma_[i] = np_max(sigma[i], w_.slip_memory * sigma_[i]);
  }
  double effort[kJoints], pull[kJoints];  // pull: the linear part of the quadratic pulls
  for (int j = 0; j < kJoints; ++j) {
    effort[j] = 2.0 * (w_.effort * (1.0 + w_.slip * sigma[j / 2]) + w_.smoothing);
    pull[j] = w_.smoothing * torque_prev[j];
  }
  if (w_.null_space_reference != 0.0) {  // rho_r ||tau - K_1 S||^2, K_1 = -diag(k)
    for (int j = 0; j < kJoints; ++j) {
      effort[j] = effort[j] + 2.0 * w_.null_space_reference;
      pull[j] = pull[j] - reference_gain_[j] * slip[j];
    }
  }
  if (w_.hard_equality) {
    for (int k = 0; k < kJoints * kJoints; ++k) H[k] = 0.0;
    for (int j = 0; j < kJoints; ++j) {
      H[j * kJoints + j] = effort[j];
      f[j] = -2.0 * pull[j];
    }
  } else {
    double weighted[24];
    for (int j = 0; j < kJoints; ++j)
      for (int a = 0; a < 3; ++a) weighted[3 * j + a] = jac[3 * j + a] * tracking_[a];
    for (int i = 0; i < kJoints; ++i) {
      for (int j = 0; j < kJoints; ++j) H[i * kJoints + j] = 2.0 * dot(weighted + 3 * i, jac + 3 * j, 3);
      H[i * kJoints + i] += effort[i];
      f[i] = -2.0 * (dot(weighted + 3 * i, wrench, 3) + pull[i]);
    }
  }
  // rows of A: the pyramids, then C^T if the tracking is a hard equality
  std::copy(G_.begin(), G_.end(), A);
  if (n_eq_) {
    double* eq = A + static_cast<size_t>(n_ineq_) * kJoints;
    for (int a = 0; a < 3; ++a)
      for (int j = 0; j < kJoints; ++j) eq[a * kJoints + j] = jac[3 * j + a];
  }
  for (int j = 0; j < kJoints; ++j) {
    bupper[j] = upper_[j] - feedforward[j];
    blower[j] = -upper_[j] - feedforward[j];
  }
  const double cone = w_.mu * cone_scale_;
  for (int i = 0; i < kCasters; ++i) {
    const double h = cone * normal_load[i] / (1.0 + w_.mu_slip * sigma[i]);
    for (int k = 0; k < faces_; ++k) {
      bupper[kJoints + i * faces_ + k] = h;
      blower[kJoints + i * faces_ + k] = kNoLower;
    }
  }
  for (int a = 0; a < n_eq_; ++a) bupper[kJoints + n_ineq_ + a] = blower[kJoints + n_ineq_ + a] = wrench[a];
  const int total = bounds();
  for (int k = 0; k < total; ++k) sense[k] = k < kJoints + n_ineq_ ? 0 : 5;
}

}  // namespace pcv

namespace pcv {

bool saturated_min_norm(const double* jac, const double* wrench, const double* feedforward,
                        const double* limits, double* torques) {
  double x[3], base[kJoints];
  solve_normal(jac, wrench, x);
  apply(jac, x, base);
  return saturate(base, feedforward, limits, torques);
}

bool saturated_feedforward(const double* feedforward, const double* limits, double* torques) {
  const double zeros[kJoints] = {0};
  return saturate(zeros, feedforward, limits, torques);
}

}  // namespace pcv
