// FrictionEstimator: allocator/estimation/friction.py on doubles, formula for formula.
#include <algorithm>
#include <cmath>
#include <limits>

#include "core.hpp"

namespace pcv {

FrictionEstimator::FrictionEstimator(const VehicleParams& v, const FrictionParams& p) : v_(v), p_(p) {
  reset();
}

void FrictionEstimator::reset() {
  for (int i = 0; i < kCasters; ++i) {
    mu_[i] = p_.mu_nominal;
    since_[i] = std::numeric_limits<double>::infinity();
  }
  started_ = false;
  for (int j = 0; j < kJoints; ++j)
    momentum0_[j] = integral_[j] = external_[j] = rate_prev_[j] = command_[j] = 0.0;
}

void FrictionEstimator::command(const double* torques) { std::copy(torques, torques + kJoints, command_); }

void FrictionEstimator::update(const double* qdot, const double* steer, const double* jac,
                               const double* twist, const double* rate_pred, const double* slip,
                               const bool* subset, double dt, FrictionOut& out) {
  // the momentum observer: r = K (int (tau - M_f - r) dt - (p - p0)), p = D (qdot + [steer] wz)
  double momentum[kJoints];
  for (int j = 0; j < kJoints; ++j) momentum[j] = p_.inertia[j] * (j % 2 ? qdot[j] + twist[2] : qdot[j]);
  if (started_) {
    for (int j = 0; j < kJoints; ++j) {
      const double rate = rate_prev_[j];
      const double loss = v_.viscous[j] * rate + v_.coulomb[j] * std::tanh(rate / v_.coulomb_smoothing);
      integral_[j] += (command_[j] - loss - external_[j]) * dt;
      external_[j] = p_.bandwidth * (integral_[j] - (momentum[j] - momentum0_[j]));
    }
  } else {
    started_ = true;
    std::copy(momentum, momentum + kJoints, momentum0_);
  }
  std::copy(qdot, qdot + kJoints, rate_prev_);
  for (int j = 0; j < kJoints; ++j) out.force[j] = external_[j] / p_.arm[j];

  // normal loads: least-norm N with sum N = m g, sum N x = -m H a_x, sum N y = -m H a_y
  double wrench[2] = {0.0, 0.0};
  for (int j = 0; j < kJoints; ++j) {
    wrench[0] += jac[3 * j] * external_[j];
    wrench[1] += jac[3 * j + 1] * external_[j];
  }
  const double accel[2] = {wrench[0] / p_.total_mass, wrench[1] / p_.total_mass};
  double x[kCasters], y[kCasters];
  for (int i = 0; i < kCasters; ++i) {
    x[i] = p_.axis_x[i] - v_.caster_offset * std::cos(steer[i]);
    y[i] = p_.axis_y[i] - v_.caster_offset * std::sin(steer[i]);
  }
  const double* rows[3] = {nullptr, x, y};
  const double ones[kCasters] = {1.0, 1.0, 1.0, 1.0};
  rows[0] = ones;
  double gram[9];
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) {
      double sum = 0.0;
      for (int i = 0; i < kCasters; ++i) sum += rows[a][i] * rows[b][i];
      gram[3 * a + b] = sum;
    }
  const double tilt = -p_.total_mass * p_.com_height;
  const double rhs[3] = {p_.total_mass * p_.gravity, tilt * accel[0], tilt * accel[1]};
  double multipliers[3];
  const bool solved = solve3(gram, rhs, multipliers);
  for (int i = 0; i < kCasters; ++i) {
    const double stat = v_.normal_load_static[i];
    if (!solved) {
      out.load[i] = stat;
      continue;
    }
    const double n = multipliers[0] + x[i] * multipliers[1] + y[i] * multipliers[2];
    out.load[i] = std::max(n, 0.1 * stat);  // friction.MIN_LOAD_FRACTION
  }

  // the estimate
  const double follow = -std::expm1(-dt / p_.slip_time_constant);
  const double relax = -std::expm1(-dt / p_.recovery_time);
  for (int i = 0; i < kCasters; ++i) {
    const int roll = 2 * i, st = 2 * i + 1;
    out.measured[i] = std::hypot(out.force[roll], out.force[st]) / out.load[i];
    const double sigma = std::hypot(slip[roll], slip[st]);
    const bool outside = !(subset[roll] && subset[st]);
    const double excess_roll = slip[roll] * std::max(std::abs(rate_pred[roll]), p_.slip_floor[roll]);
    const double excess_steer = slip[st] * std::max(std::abs(rate_pred[st]), p_.slip_floor[st]);
    const bool dissipating = external_[roll] * excess_roll + external_[st] * excess_steer > 0.0;
    const bool slipping = outside && sigma >= p_.slip_threshold && dissipating;
    since_[i] = slipping ? 0.0 : since_[i] + dt;
    double mu;
    if (slipping) {
      mu = mu_[i] + follow * (out.measured[i] - mu_[i]);
    } else {
      const double gripping = std::max(mu_[i], out.measured[i]);
      mu = since_[i] > p_.hold_time ? gripping + relax * (p_.mu_nominal - gripping) : gripping;
    }
    mu_[i] = std::min(std::max(mu, p_.mu_floor), p_.mu_nominal);
    out.mu[i] = mu_[i];
    out.slipping[i] = slipping;
  }
  // FrictionEstimator.distrusted (eq. N8): the one wheel below distrust_below of the
  // nominal mu while every other is at least distrust_others of it
  int low = -1, n_low = 0;
  bool others_high = true;
  for (int i = 0; i < kCasters; ++i) {
    if (mu_[i] < p_.distrust_below * p_.mu_nominal) {
      low = i;
      ++n_low;
    } else if (!(mu_[i] >= p_.distrust_others * p_.mu_nominal)) {
      others_high = false;
    }
  }
  for (int i = 0; i < kCasters; ++i) out.distrusted[i] = n_low == 1 && others_high && i == low;
}

void FrictionEstimator::pyramid_loads(const double* mu, const double* load, double mu_pyramid,
                                      double* out) const {
  const double share = (1.0 - p_.margin) / mu_pyramid;
  for (int i = 0; i < kCasters; ++i) out[i] = load[i] * (mu[i] * share);
}

}  // namespace pcv
