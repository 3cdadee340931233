// Kinematics C(phi), the 3x3 solve, the reduced dynamics A, B in closed form and the
// computed-torque law. References: allocator/model/kinematics.py, allocator/linalg.py,
// allocator/model/dynamics.py (pinocchio, the oracle), allocator/control/law.py.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "core.hpp"

namespace pcv {
namespace {
constexpr double kPi = 3.141592653589793;
constexpr double kHalfPi = kPi / 2;  // == np.pi / 2
// allocator/control/law.py: MAX_COMMANDED_SPEED [m/s], MAX_COMMANDED_YAW_RATE [rad/s]
constexpr double kMaxCommandedSpeed = 2.0;
constexpr double kMaxCommandedYawRate = 2.0;

inline double dot3(const double* a, const double* b) { return (a[0] * b[0] + a[1] * b[1]) + a[2] * b[2]; }

// law.py feedback_scale: the largest s in [0, 1] with |velocity + s feedback| <= bound
// (the same operations in the same order)
double feedback_scale(const double* velocity, const double* feedback, int n, double bound) {
  const double limit = bound * bound;
  double reached = 0.0, aa = 0.0, peak = 0.0;
  for (int k = 0; k < n; ++k) {
    reached += (velocity[k] + feedback[k]) * (velocity[k] + feedback[k]);
    aa += velocity[k] * velocity[k];
    peak = std::max(peak, std::fabs(feedback[k]));
  }
  if (reached <= limit) return 1.0;
  if (aa >= limit || !(peak > 0.0)) return 0.0;
  double uu = 0.0, vu = 0.0;
  for (int k = 0; k < n; ++k) {
    const double u = feedback[k] / peak;
    uu += u * u;
    vu += velocity[k] * u;
  }
  const double norm = std::sqrt(uu);
  const double along = vu / norm;
  const double reach = std::sqrt(std::max(0.0, along * along - (aa - limit))) - along;
  return std::min(1.0, std::max(0.0, reach / (peak * norm)));
}
}  // namespace

Kinematics::Kinematics(const VehicleParams& v) {
  const double r = v.wheel_radius, b = v.caster_offset, h = v.caster_distance;
  for (int i = 0; i < kCasters; ++i) {
    const double beta = v.caster_angles[i];
    const double sb = std::sin(beta), cb = std::cos(beta);
    for (int k = 0; k < 6; ++k) k0_[i][k] = kc_[i][k] = ks_[i][k] = 0.0;
    kc_[i][0] = 1.0 / r;
    kc_[i][2] = -h * sb / r;
    ks_[i][1] = 1.0 / r;
    ks_[i][2] = h * cb / r;
    k0_[i][5] = -1.0;
    kc_[i][4] = 1.0 / b;
    kc_[i][5] = h * cb / b;
    ks_[i][3] = -1.0 / b;
    ks_[i][5] = h * sb / b;
  }
}

void Kinematics::jacobian(const double* steer, double* jac) const {
  for (int i = 0; i < kCasters; ++i) {
    const double c = std::cos(steer[i] - 0.0), s = std::cos(steer[i] - kHalfPi);
    for (int k = 0; k < 6; ++k) jac[6 * i + k] = (c * kc_[i][k] + s * ks_[i][k]) + k0_[i][k];
  }
}

void Kinematics::jacobian_and_dsteer(const double* steer, double* jac, double* djac) const {
  for (int i = 0; i < kCasters; ++i) {
    const double c = std::cos(steer[i] - 0.0), s = std::cos(steer[i] - kHalfPi);
    const double dc = std::cos(steer[i] + kHalfPi);  // -sin
    for (int k = 0; k < 6; ++k) {
      jac[6 * i + k] = (c * kc_[i][k] + s * ks_[i][k]) + k0_[i][k];
      djac[6 * i + k] = dc * kc_[i][k] + c * ks_[i][k];
    }
  }
}

bool solve3(const double* m, const double* rhs, double* out) {
  const double a = m[0], b = m[1], c = m[2], d = m[3], e = m[4], f = m[5], g = m[6], h = m[7],
               i = m[8];
  const double x = rhs[0], y = rhs[1], z = rhs[2];
  const double co_a = e * i - f * h, co_b = f * g - d * i, co_c = d * h - e * g;
  const double det = a * co_a + b * co_b + c * co_c;
  double scale = std::abs(a);
  for (double v : {b, c, d, e, f, g, h, i}) scale = std::max(scale, std::abs(v));
  if (!(std::abs(det) > 1e-12 * std::pow(scale, 3.0))) return false;  // also NaN
  const double inv = 1.0 / det;
  out[0] = (co_a * x + (c * h - b * i) * y + (b * f - c * e) * z) * inv;
  out[1] = (co_b * x + (a * i - c * g) * y + (c * d - a * f) * z) * inv;
  out[2] = (co_c * x + (b * g - a * h) * y + (a * e - b * d) * z) * inv;
  return true;
}

// A number as the URDF writes it (allocator's urdf generator: f"{x:.{digits}g}"), read back.
static double urdf_number(double x, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*g", digits, x);
  return std::strtod(buf, nullptr);
}

// The mass model is the one pinocchio reads: the vehicle's numbers as the URDF states
// them (steering-axis positions to 12 significant digits, masses, moments and offsets to
// 10), so the closed form and the oracle are the same model. (With the unrounded axis
// positions B differs from pinocchio by ~1e-13 relative: the URDF's rounding, amplified
// by C's 1/b.) The kinematics C stays exact, as in the numpy path.
Dynamics::Dynamics(const VehicleParams& v) : kin_(v), v_(v) {
  for (int i = 0; i < kCasters; ++i) {
    p_[i][0] = urdf_number(v.caster_distance * std::cos(v.caster_angles[i]), 12);
    p_[i][1] = urdf_number(v.caster_distance * std::sin(v.caster_angles[i]), 12);
  }
  v_.chassis_mass = urdf_number(v.chassis_mass, 10);
  v_.chassis_izz = urdf_number(v.chassis_izz, 10);
  v_.link_mass = urdf_number(v.link_mass, 10);
  v_.link_izz = urdf_number(v.link_izz, 10);
  v_.wheel_mass = urdf_number(v.wheel_mass, 10);
  v_.wheel_axle = urdf_number(v.wheel_axle, 10);
  v_.wheel_diam = urdf_number(v.wheel_diam, 10);
  link_trail_ = -urdf_number(-v.caster_offset / 2, 10);  // link centre of mass: x = -b/2
  wheel_trail_ = -urdf_number(-v.caster_offset, 10);     // wheel axle: x = -b
}

void Dynamics::compute(const double* steer, const double* nu, double* A, double* B) const {
  double jac[24], djac[24];
  kin_.jacobian_and_dsteer(steer, jac, djac);
  const double vx = nu[0], vy = nu[1], wz = nu[2];
  for (int k = 0; k < 9; ++k) A[k] = 0.0;
  // chassis: centre of mass on the vertical through the origin of L
  A[0] = A[4] = v_.chassis_mass;
  A[8] = v_.chassis_izz;
  B[0] = v_.chassis_mass * (-wz * vy);
  B[1] = v_.chassis_mass * (wz * vx);
  B[2] = 0.0;
  const double vertical = v_.link_izz + v_.wheel_diam;  // moments turning at g^T nu
  for (int i = 0; i < kCasters; ++i) {
    const double* roll = jac + 6 * i;
    const double* st = jac + 6 * i + 3;
    const double phidot = dot3(st, nu);
    const double g[3] = {st[0], st[1], st[2] + 1.0};
    const double omega = dot3(g, nu);                    // the caster's vertical rate
    const double gdot_nu = dot3(djac + 6 * i + 3, nu) * phidot;
    const double rdot_nu = dot3(djac + 6 * i, nu) * phidot;
    const double c = std::cos(steer[i] - 0.0), s = std::cos(steer[i] - kHalfPi);
    const double e[2] = {c, s}, n[2] = {-s, c};
    const double px = p_[i][0], py = p_[i][1];
    const double masses[2] = {v_.link_mass, v_.wheel_mass};
    const double trail[2] = {link_trail_, wheel_trail_};
    for (int body = 0; body < 2; ++body) {
      const double m = masses[body], d = trail[body];
      if (m == 0.0) continue;
      double G[2][3] = {{1.0 - d * n[0] * g[0], -d * n[0] * g[1], -py - d * n[0] * g[2]},
                        {-d * n[1] * g[0], 1.0 - d * n[1] * g[1], px - d * n[1] * g[2]}};
      const double u[2] = {dot3(G[0], nu), dot3(G[1], nu)};
      const double acc[2] = {d * phidot * omega * e[0] - d * gdot_nu * n[0] - wz * u[1],
                             d * phidot * omega * e[1] - d * gdot_nu * n[1] + wz * u[0]};
      for (int a = 0; a < 3; ++a) {
        B[a] += m * (G[0][a] * acc[0] + G[1][a] * acc[1]);
        for (int k = 0; k < 3; ++k) A[3 * a + k] += m * (G[0][a] * G[0][k] + G[1][a] * G[1][k]);
      }
    }
    for (int a = 0; a < 3; ++a) {
      B[a] += vertical * g[a] * gdot_nu + v_.wheel_axle * roll[a] * rdot_nu;
      for (int k = 0; k < 3; ++k)
        A[3 * a + k] += vertical * g[a] * g[k] + v_.wheel_axle * roll[a] * roll[k];
    }
  }
}

Law::Law(const VehicleParams& v, const double* kp, const double* kd, bool friction_compensation)
    : dyn_(v), v_(v), friction_(friction_compensation) {
  for (int k = 0; k < 3; ++k) {
    kp_[k] = kp[k];
    kd_[k] = kd[k];
  }
}

void Law::compute(const double* ref_pose, const double* ref_velocity, const double* ref_acceleration,
                  const double* pose, const double* twist, const double* steer,
                  const double* joint_rate, LawOut& out) const {
  const double x = pose[0], y = pose[1], psi = pose[2];
  const double vx = twist[0], vy = twist[1], wz = twist[2];
  const double c = std::cos(psi), s = std::sin(psi);
  // Python's float %: fmod, then the sign of the divisor
  const double two_pi = 2.0 * kPi;
  double mod = std::fmod(kPi - (ref_pose[2] - psi), two_pi);
  if (mod != 0.0) {
    if ((two_pi < 0) != (mod < 0)) mod += two_pi;
  } else {
    mod = std::copysign(0.0, two_pi);
  }
  const double error[3] = {ref_pose[0] - x, ref_pose[1] - y, kPi - mod};
  // the velocity the position feedback commands, bounded (law.py's module docstring)
  double fed[3] = {error[0], error[1], error[2]};
  double f[3];
  for (int a = 0; a < 3; ++a) f[a] = kd_[a] > 0.0 ? kp_[a] / kd_[a] * error[a] : 0.0;
  const double cx = ref_velocity[0] + f[0], cy = ref_velocity[1] + f[1];
  if (cx * cx + cy * cy > kMaxCommandedSpeed * kMaxCommandedSpeed) {
    const double scale = feedback_scale(ref_velocity, f, 2, kMaxCommandedSpeed);
    fed[0] = scale * error[0];
    fed[1] = scale * error[1];
  }
  if (std::fabs(ref_velocity[2] + f[2]) > kMaxCommandedYawRate)
    fed[2] = feedback_scale(ref_velocity + 2, f + 2, 1, kMaxCommandedYawRate) * error[2];
  const double ux = ref_acceleration[0] + kd_[0] * (ref_velocity[0] - (c * vx - s * vy)) + kp_[0] * fed[0];
  const double uy = ref_acceleration[1] + kd_[1] * (ref_velocity[1] - (s * vx + c * vy)) + kp_[1] * fed[1];
  const double uz = ref_acceleration[2] + kd_[2] * (ref_velocity[2] - wz) + kp_[2] * fed[2];
  const double accel[3] = {c * ux + s * uy + wz * vy, -s * ux + c * uy - wz * vx, uz};
  double A[9], B[3];
  dyn_.compute(steer, twist, A, B);
  for (int a = 0; a < 3; ++a) {
    out.wrench[a] = dot3(A + 3 * a, accel) + B[a];
    out.acceleration[a] = accel[a];
    out.pose_error[a] = error[a];
  }
  for (int j = 0; j < kJoints; ++j)
    out.feedforward[j] = friction_ ? v_.viscous[j] * joint_rate[j] +
                                         v_.coulomb[j] * std::tanh(joint_rate[j] / v_.coulomb_smoothing)
                                   : 0.0;
}

}  // namespace pcv
