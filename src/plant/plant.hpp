// pcv_sim._plant: the plant's per-step arithmetic in C++ (motor drivers, encoders, contact
// geometry and ground truth), the "compiled" backend of pcv_sim.dart_plant.DartPlant.
//
// The Python classes (pcv_sim/motor_driver.py, pcv_sim/encoder.py, DartPlant._geometry and
// DartPlant.truth) are the reference; these kernels evaluate the same scalar formulas
// in the same order, so that every output is bit-identical to theirs (not merely equal
// to round-off): the build has no fast-math, no FMA contraction and no builtin math
// (no sin/cos fusion into sincos); cos, sin, atan2 and sqrt are the C library's, as in
// Python's math module. The two functions whose Python results are not the C
// library's are called back in Python: numpy's tanh (SIMD, differs from libm in the
// last bit) and math.hypot (CPython's own algorithm); see module.cpp.
#pragma once

#include <cmath>
#include <cstdint>

namespace plant {

constexpr int kJoints = 8;   // roll_1, steer_1, ..., roll_4, steer_4
constexpr int kCasters = 4;
constexpr int kTruthSize = 42;  // pose 3, twist 3, slip 4x2, mu 4, points 4x2, q 8, qdot 8

// The eight motor drivers (pcv_sim/motor_driver.py: watchdog, saturation, current lag,
// back-EMF envelope, drive-train friction). Joint order throughout.
struct Drivers {
  double torque_max[kJoints];
  double neg_torque_max[kJoints];
  double slope[kJoints];  // torque_max / no_load_speed [N m s/rad]
  double watchdog_timeout = 0.0;
  double alpha = 1.0;  // 1 - exp(-dt / T), computed by the caller (math.expm1)

  double command[kJoints] = {};  // saturated reference [N m]
  double torque[kJoints] = {};   // delivered motor torque [N m]
  double last_command_stamp = 0.0;
  unsigned saturated = 0, limited = 0;  // bit masks, bit j for joint j
  bool tripped = false;

  void reset(double stamp) {
    for (int j = 0; j < kJoints; ++j) command[j] = torque[j] = 0.0;
    last_command_stamp = stamp;
    saturated = limited = 0;
    tripped = false;
  }

  // MotorDriver.command on a finite (8,) vector.
  void set_command(const double* values, double stamp) {
    unsigned mask = 0;
    for (int j = 0; j < kJoints; ++j) {
      double value = values[j];
      if (value > torque_max[j]) {
        value = torque_max[j];
        mask |= 1u << j;
      } else if (value < neg_torque_max[j]) {
        value = neg_torque_max[j];
        mask |= 1u << j;
      }
      command[j] = value;
    }
    saturated = mask;
    last_command_stamp = stamp;
  }

  // The watchdog test of a step at ``stamp`` (latched into ``tripped``): true if the
  // reference is zero this step.
  bool watchdog(double stamp) {
    const bool now = stamp - last_command_stamp > watchdog_timeout;
    tripped = tripped || now;
    return now;
  }

  // MotorDriver.step_values after the watchdog: rates (8,) [rad/s], loss (8,) the
  // friction torques [N m]; writes applied (8,) = limited motor torque - loss.
  void advance(bool zero_reference, const double* rate, const double* loss, double* applied) {
    unsigned mask = limited;
    for (int j = 0; j < kJoints; ++j) {
      const double tau = torque[j];
      const double ref = zero_reference ? 0.0 : command[j];
      const double value = tau + alpha * (ref - tau);
      const double drop = slope[j] * rate[j];
      double high = torque_max[j];
      high -= drop;
      if (high < 0.0) high = 0.0;
      double low = neg_torque_max[j];
      low -= drop;
      if (low > 0.0) low = 0.0;
      double out = (value > high || high != high) ? high : value;
      if (out < low || low != low) out = low;
      if (out != value) mask |= 1u << j;
      torque[j] = out;
      applied[j] = out - loss[j];
    }
    limited = mask;
  }
};

// _Friction: viscous qdot + coulomb tanh(qdot / smoothing), in two halves around the
// tanh (numpy's, called by the binding).
struct Friction {
  double viscous[kJoints];
  double coulomb[kJoints];
  double smoothing = 1.0;

  void ratios(const double* rate, double* ratio) const {
    for (int j = 0; j < kJoints; ++j) ratio[j] = rate[j] / smoothing;
  }
  void torques(const double* rate, const double* tanh_ratio, double* loss) const {
    for (int j = 0; j < kJoints; ++j) loss[j] = viscous[j] * rate[j] + coulomb[j] * tanh_ratio[j];
  }
};

// The eight encoders (pcv_sim/encoder.py): counts n = rint(q / dq) - offset, readings n dq,
// rates (n - n_last) dq / period. rint (half to even, the sign of a zero kept) is what
// Encoder.sample's ``round(x) or copysign(0.0, x)`` computes, and np.rint for
// non-finite angles.
struct Encoders {
  double resolution = 1.0;       // dq [rad / count]
  double rate_resolution = 1.0;  // dq / period [rad/s per count]
  double offset[kJoints] = {};
  double last[kJoints] = {};

  // angles (8,) [rad] (noise already added); writes readings (8,) and rates (8,).
  void sample(const double* angles, double* readings, double* rates) {
    for (int j = 0; j < kJoints; ++j) {
      const double count = std::rint(angles[j] / resolution) - offset[j];
      readings[j] = count * resolution;
      rates[j] = (count - last[j]) * rate_resolution;
      last[j] = count;
    }
  }
};

// DartPlant._geometry: rotation (first two rows), per caster (cos phi, sin phi) and the
// wheel centre (x, y) in W, from the FreeJoint's (rotation vector, translation) and the
// steering angles.
struct Geometry {
  double rotation[6];         // r00 r01 r02 r10 r11 r12
  double steer[kCasters][2];  // cos, sin
  double center[kCasters][2];  // x, y [m]
};

struct Vehicle {
  double caster_axis[kCasters][3];  // wheel axle below each steering axis, in L [m]
  double caster_offset = 0.0;       // b [m]
  double wheel_radius = 0.0;        // r [m]

  // q: the skeleton's positions; steer_dof[i]: DART dof of caster i's steering joint.
  void geometry(const double* q, const int64_t* steer_dof, Geometry& g) const {
    double x = q[0], y = q[1], z = q[2];
    const double angle = std::sqrt(x * x + y * y + z * z);
    double* r = g.rotation;
    if (angle < 1e-12) {  // first order
      r[0] = 1.0, r[1] = -z, r[2] = y, r[3] = z, r[4] = 1.0, r[5] = -x;
    } else {
      const double c = std::cos(angle), s = std::sin(angle);
      x = x / angle, y = y / angle, z = z / angle;
      const double t = 1.0 - c;
      r[0] = c + x * x * t;
      r[1] = x * y * t - z * s;
      r[2] = x * z * t + y * s;
      r[3] = y * x * t + z * s;
      r[4] = c + y * y * t;
      r[5] = y * z * t - x * s;
    }
    const double px = q[3], py = q[4], b = caster_offset;
    for (int i = 0; i < kCasters; ++i) {
      const double phi = q[steer_dof[i]];
      const double cos = std::cos(phi), sin = std::sin(phi);
      const double ax = caster_axis[i][0], ay = caster_axis[i][1], az = caster_axis[i][2];
      const double ox = ax - b * cos, oy = ay - b * sin;
      g.steer[i][0] = cos, g.steer[i][1] = sin;
      g.center[i][0] = px + r[0] * ox + r[1] * oy + r[2] * az;
      g.center[i][1] = py + r[3] * ox + r[4] * oy + r[5] * az;
    }
  }

  // DartPlant.truth's values (kTruthSize, the PlantTruth fields in order) from the
  // geometry of q, the [w; v] in W of the chassis origin and of each wheel centre, the
  // mu in effect, and the joints' DART dofs; hypot(x, y) is Python's math.hypot.
  template <class Hypot>
  void truth(const double* q, const double* qdot, const Geometry& g, const double* chassis,
             const double* const* wheel, const double* mu, const int64_t* joint_dof,
             Hypot hypot, double* out) const {
    const double* rot = g.rotation;
    const double r00 = rot[0], r01 = rot[1], r10 = rot[3], r11 = rot[4];
    const double psi = std::atan2(r10, r00);
    const double wz = chassis[2], vx = chassis[3], vy = chassis[4];
    const double cos = std::cos(psi), sin = std::sin(psi);
    out[0] = q[3], out[1] = q[4], out[2] = psi;
    out[3] = cos * vx + sin * vy;
    out[4] = -sin * vx + cos * vy;
    out[5] = wz;
    const double r = wheel_radius;
    for (int i = 0; i < kCasters; ++i) {
      const double c = g.steer[i][0], s = g.steer[i][1];
      double hx = r00 * c + r01 * s, hy = r10 * c + r11 * s;  // caster heading in W
      const double norm = hypot(hx, hy);
      hx = hx / norm, hy = hy / norm;
      const double* w = wheel[i];
      const double cx = w[3] - r * w[1], cy = w[4] + r * w[0];  // v + w x (-r e_z)
      out[6 + 2 * i] = hx * cx + hy * cy;
      out[7 + 2 * i] = -hy * cx + hx * cy;
    }
    for (int i = 0; i < kCasters; ++i) out[14 + i] = mu[i];
    for (int i = 0; i < kCasters; ++i) out[18 + 2 * i] = g.center[i][0], out[19 + 2 * i] = g.center[i][1];
    for (int j = 0; j < kJoints; ++j) out[26 + j] = q[joint_dof[j]], out[34 + j] = qdot[joint_dof[j]];
  }
};

}  // namespace plant
