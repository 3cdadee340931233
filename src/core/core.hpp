// The compiled control core of pcv-allocator: plain C++17, no Python types.
//
// Every kernel here re-implements a numpy function of the allocator package with the
// same formulas and, where it matters for round-off, the same order of operations;
// the numpy code is the reference and the test oracle (tests/compiled/).
//
// Conventions (as in allocator/): joint order [roll_1, steer_1, ..., roll_4, steer_4];
// body twist nu = (vx, vy, wz) in the body frame L; pose (x, y, psi) in the world W;
// matrices row-major; C = jacobian (8, 3) with qdot = C nu.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

namespace pcv {

constexpr int kJoints = 8;
constexpr int kCasters = 4;
constexpr int kTriples = 56;   // C(8, 3)
constexpr int kSubsets = 163;  // subsets of M = 8..4 joints

// The vehicle's numbers the kernels need (read once from a Vehicle object).
struct VehicleParams {
  double wheel_radius = 0, caster_offset = 0, caster_distance = 0;  // r, b, h [m]
  std::array<double, kCasters> caster_angles{};                      // beta_i [rad]
  double chassis_mass = 0, chassis_izz = 0;                          // [kg], [kg m^2]
  double link_mass = 0, link_izz = 0;                                // steering link (fork)
  double wheel_mass = 0, wheel_axle = 0, wheel_diam = 0;             // spin / vertical moment
  std::array<double, kJoints> torque_max{}, viscous{}, coulomb{};
  double coulomb_smoothing = 0.05;                                   // [rad/s]
  double mu = 1.0;
  double counts_per_rev = 1.0;
  std::array<double, kCasters> normal_load_static{};                // [N]
};

// C(phi) and dC/dphi as the affine template K0 + Kc cos(phi) + Ks sin(phi) of
// allocator's CasterKinematics (same coefficients, same evaluation order).
class Kinematics {
 public:
  explicit Kinematics(const VehicleParams& v);
  // jac (24): C at the steering angles steer (4).
  void jacobian(const double* steer, double* jac) const;
  // jac, djac (24 each): C and its row-wise derivative by the row's own steering angle.
  void jacobian_and_dsteer(const double* steer, double* jac, double* djac) const;

 private:
  // per caster: constant, cos and sin coefficients of (roll row, steer row), 6 each
  double k0_[kCasters][6]{}, kc_[kCasters][6]{}, ks_[kCasters][6]{};
};

// allocator.linalg.solve3 in double arithmetic, operation for operation: solves the
// 3x3 system m (9, row-major) x = rhs; false if singular to working precision.
bool solve3(const double* m, const double* rhs, double* x);

// odometry.integrate_pose: advances pose (x, y, psi) in W by the body twist held for dt
// [s], rotating with the midpoint heading.
void integrate_pose(double* pose, const double* twist, double dt);

// -- estimator ---------------------------------------------------------------------------

struct EstimatorParams {
  double length_scale = 0;     // L [m] (resolved: never 0)
  double min_volume = 0.05;
  double consensus_factor = 3.0;
  int window = 10;
  std::array<double, kJoints> angle_noise{};  // [rad] (resolved per joint)
  double rate_noise_floor = 1e-3;
  std::array<double, kJoints> slip_floor{};   // [rad/s]
  double slip_max = 10.0;
  double spike_gate = 8.0;
};

struct EstimateOut {
  double* twist;        // (3)
  double* twist_naive;  // (3)
  double* pose;         // (3) the current pose (after integration if asked)
  double* slip;         // (8)
  bool* subset;         // (8)
  double* joint_rate_pred;  // (8)
  double* jacobian;     // (24)
  double variance = 0, noise_variance = 0;
  bool consensus = false;
  int subset_index = 0;  // into subset_mask()
};

// SlipEstimator.estimate of allocator's estimation module: 56 triples by cofactors,
// subset variances over 163 subsets, the consensus choice of M, least squares on the
// chosen subset (current frame and window), slip ratios with guard and clip, the window
// of past frames, the spike gate, pose integration and the naive twist.
class Estimator {
 public:
  Estimator(const VehicleParams& vehicle, const EstimatorParams& params, const double* pose);
  void reset(const double* pose);
  // One frame; writes into out (no allocation). Inputs are not checked (like numpy's).
  void estimate(const double* q, const double* qdot, double dt, bool integrate, EstimateOut& out);

  const double* pose() const { return pose_; }
  void set_pose(const double* pose);
  int frames() const { return n_pos_; }  // positions held in the window
  double span() const { return span_; }  // [s] the window's unrounded span
  const EstimatorParams& params() const { return params_; }

  static const std::array<std::array<bool, kJoints>, kSubsets>& subset_masks();
  static const std::array<std::array<int, 3>, kTriples>& triples();

 private:
  bool solve_twist(const double* normal, const double* rhs, const double* rows,
                   const double* rates, double* twist) const;
  void noise(double span, double* noise, double* scale) const;

  Kinematics kin_;
  EstimatorParams params_;
  double to_scaled_[3];
  double min_volume2_, consensus2_;
  double pose_[3];
  // window: ring buffers of (q, dt) (window + 1) and C (window)
  std::vector<double> pos_q_, pos_dt_, jac_ring_;
  int pos_head_ = 0, n_pos_ = 0, jac_head_ = 0, n_jac_ = 0;
  double jac_sum_[24];
  double span_ = 0.0;
};

// -- dynamics and control law ------------------------------------------------------------

// A(phi) (3x3) and B(phi, nu) (3) of eq. (12) in closed form, caster masses included.
// Derivation (Kane's equations with the generalized speeds nu; equal to
// A = T^T M T, B = T^T (M Tdot nu + h) with T = [I_3; C]): every body moves in the
// plane and turns about the vertical, so a point mass m at body position r(phi) with
// velocity u = G(phi) nu (in L) adds m G^T G to A and m G^T (Gdot nu + wz J u) to B
// (J the 90 degree rotation), and a vertical moment I turning at rate g^T nu adds
// I g g^T and I g (gdot^T nu). Per caster: the steering link's centre of mass trails
// the steering axis p_i by b/2 and the wheel's by b, so G = [I_2, J p_i] - d n g^T with
// heading e = (cos phi, sin phi), n = J e and g = c_steer + e3 (the caster's vertical
// rate is phidot + wz); the link and wheel turn about the vertical at g^T nu
// (moments J_link + I_wheel,diam), and the wheel spins at c_roll^T nu (I_wheel,axle);
// the wheel's gyroscopic moment is horizontal and does no work. Held to pinocchio.
class Dynamics {
 public:
  explicit Dynamics(const VehicleParams& v);
  void compute(const double* steer, const double* twist, double* A, double* B) const;
  const Kinematics& kinematics() const { return kin_; }

 private:
  Kinematics kin_;
  VehicleParams v_;
  double p_[kCasters][2];  // steering axis positions in L
  double link_trail_, wheel_trail_;  // [m] behind the steering axis: b/2 and b
};

struct LawOut {
  double* wrench;        // (3)
  double* feedforward;   // (8)
  double* acceleration;  // (3) commanded body acceleration
  double* pose_error;    // (3)
};

// ComputedTorqueLaw._compute: u = Xdd_d + K_D (Xd_d - Xd) + K_P (X_d - X) in W, the exact
// conversion to a body acceleration, F = A nudot + B, feedforward M_f(qdot).
class Law {
 public:
  Law(const VehicleParams& v, const double* kp, const double* kd, bool friction_compensation);
  void compute(const double* ref_pose, const double* ref_velocity, const double* ref_acceleration,
               const double* pose, const double* twist, const double* steer,
               const double* joint_rate, LawOut& out) const;

 private:
  Dynamics dyn_;
  VehicleParams v_;
  double kp_[3], kd_[3];
  bool friction_;
};

// -- allocation ---------------------------------------------------------------------------

// The pinv path of Allocator._allocate: input sanitizing, (C^T)^+ F, the null-space
// term N K_1 S with its step limit, and the uniform saturation. Returns 1 if the
// allocated part was scaled down (status "saturated"), 0 otherwise ("ok").
class Pinv {
 public:
  Pinv(const VehicleParams& v, double k_roll, double k_steer);
  int allocate(const double* jac, const double* wrench, const double* slip,
               const double* feedforward, double* torques) const;

 private:
  std::array<double, kJoints> gain_{}, limits_{};
  bool null_space_;
};

// Allocator's _sanitize: copies wrench (3), slip (8) and feedforward (8) into the outputs,
// bounded: a wrench beyond WRENCH_CAP scaled to it (zeros if not finite), slips NaN -> 0 and
// clipped to +-SLIP_CAP, feedforward NaN -> 0 and +-inf -> +-largest float. In-range inputs
// are copied unchanged. Returns false if the wrench was not finite.
bool sanitize(const double* wrench_in, const double* slip_in, const double* feedforward_in,
              double* wrench, double* slip, double* feedforward);

// Allocator._result's residual ||C^T (tau - tau_ff) - F|| (2-norm; may be inf or NaN for
// absurd feedforwards: the caller handles those as numpy does).
double residual(const double* jac, const double* torques, const double* feedforward,
                const double* wrench);

// Allocator._remember: prev = tau - tau_ff, clipped to +-2 limits if its norm exceeds
// 2 min(limits) (only when the feedforward alone exceeded a limit).
void remember(const double* torques, const double* feedforward, const double* limits,
              double* prev);

// The QP's answer as motor torques: clip(x + tau_ff, -limits, limits) (solver tolerance).
void clip_torques(const double* x, const double* feedforward, const double* limits,
                  double* torques);

struct QpWeightsParams {
  bool hard_equality = false;  // tracking None
  double tracking = 100.0, effort = 1.0, slip = 20.0, smoothing = 0.01;
  int friction_faces = 8;
  double mu_slip = 1.0;
  bool torque_limits = true;
  double slip_memory = 0.999;
  double mu = 0.8;
};

// AllocationQp.build followed by DaqpBackend's array preparation: fills H (8x8), f (8),
// A (rows x 8), bupper, blower (8 + rows) and sense (8 + rows) as daqp.solve takes them.
class QpBuilder {
 public:
  QpBuilder(const VehicleParams& v, const QpWeightsParams& w);
  int rows() const { return n_ineq_ + n_eq_; }  // rows of A
  int bounds() const { return kJoints + rows(); }
  int inequalities() const { return n_ineq_; }
  int equalities() const { return n_eq_; }
  void reset();
  const double* sigma() const { return sigma_; }
  // QpProblem.violation of x (8) on the arrays build() filled: the worst excess over the
  // bounds, the pyramid rows and (if hard) the equality rows, >= 0; NaN if x . x is not
  // finite (Allocator's "non-finite solution").
  double violation(const double* x, const double* A, const double* bupper, const double* blower) const;
  void build(const double* jac, const double* wrench, const double* slip, const double* normal_load,
             const double* torque_prev, const double* feedforward, double* H, double* f, double* A,
             double* bupper, double* blower, int32_t* sense);

 private:
  QpWeightsParams w_;
  int faces_, n_ineq_, n_eq_;
  double tracking_[3];
  double cone_scale_;
  std::vector<double> G_;  // (4 faces, 8)
  double upper_[kJoints];
  double sigma_[kCasters];
};

}  // namespace pcv
