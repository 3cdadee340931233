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
#include <optional>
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

//! [frames] longest window (EstimatorConfig's MAX_WINDOW)
constexpr int kMaxWindow = 10000;
//! most joints the hysteresis holds out at once (EstimatorConfig's MAX_HELD)
constexpr int kMaxHeld = 2;

struct EstimatorParams {
  double length_scale = 0;     // L [m] (resolved: never 0)
  double min_volume = 0.05;
  double consensus_factor = 3.0;
  int window = 10;          // frames; 0: set in time (window_time)
  double window_time = 0;   // [s] with window = 0: the fewest frames spanning it
  std::array<double, kJoints> angle_noise{};  // [rad] (resolved per joint)
  double rate_noise_floor = 1e-3;
  std::array<double, kJoints> slip_floor{};   // [rad/s]
  double slip_max = 10.0;
  double spike_gate = 8.0;
  double hold_time = 0.5;  // [s] hysteresis; 0: none
  double hold_gate = 4.0;  // [-] rate-noise stds of excess that start a hold
  double hold_growth = 1.0;  // [-] a wheel held again soon: its hold times this; 1: none
  double hold_cap = 16.0;    // [-] the longest hold in multiples of hold_time
  bool smooth_rates = false;  // the friction feedforward on the window's rates (resolved)
  bool wheel_order = false;   // subset_order "wheels": passing subsets by wheels touched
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
  int frames() const { return pos_.n; }  // positions held in the window
  double span() const { return span_; }  // [s] the window's unrounded span
  const EstimatorParams& params() const { return params_; }
  const double* hold_factors() const { return factor_; }  // (4) per wheel [-]
  // SlipEstimator.distrust: from the next frame the joints of wheels (4) rank as held ones
  void distrust(const bool* wheels);
  // (8) the last frame's joint rates for the friction feedforward [rad/s]: the window's
  // if params().smooth_rates, else the frame's (SlipEstimator.feedforward_rates)
  const double* feedforward_rates() const { return feedforward_rates_; }

  static const std::array<std::array<bool, kJoints>, kSubsets>& subset_masks();
  static const std::array<std::array<int, 3>, kTriples>& triples();

 private:
  bool solve_twist(const double* normal, const double* rhs, const double* rows,
                   const double* rates, double* twist) const;
  void noise(double span, double* noise, double* scale) const;
  void hold(const std::array<bool, kJoints>& subset, const double* excess, const double* noise,
            double dt, bool consensus);

  Kinematics kin_;
  EstimatorParams params_;
  double to_scaled_[3];
  double min_volume2_, consensus2_;
  double pose_[3];
  // window: rings of (q, dt) (window + 1) and C (window); set in time, they grow
  // (doubling, up to kMaxWindow + 1) and then stay allocated
  struct Ring {
    std::vector<double> data;
    int width = 0, head = 0, n = 0, capacity = 0;
    void init(int row_width, int rows);
    double* push();  // the new last row (the ring grows if full)
    void pop() { head = (head + 1) % capacity; --n; }
    double* at(int i) { return &data[static_cast<size_t>((head + i) % capacity) * width]; }
  };
  Ring pos_, jacs_;  // rows: q (8) and dt; C (24)
  double jac_sum_[24];
  double span_ = 0.0;
  // hysteresis: held joints, time each has agreed [s], accumulated discrepancy [rad]
  bool held_[kJoints] = {};
  bool distrusted_[kJoints] = {};  // joints of the wheels the caller distrusts
  double agreed_[kJoints] = {}, drift_[kJoints] = {};
  // the hold's growth per wheel: its hold in multiples of hold_time, the time since its
  // last release or shortening [s] (inf: none)
  double factor_[kCasters] = {}, clean_[kCasters] = {};
  double feedforward_rates_[kJoints] = {};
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
  double slip_memory = 0.99;
  double mu = 0.8;
  double null_space_reference = 0.3;        // rho_r of ||tau - K_1 S||^2
  double gain_roll = 1.0, gain_steer = 0.1;  // K_1 = -diag(k) [N m per unit slip]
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
  double reference_gain_[kJoints];  // rho_r k_j
  double cone_scale_;
  std::vector<double> G_;  // (4 faces, 8)
  double upper_[kJoints];
  double sigma_[kCasters];
};

// -- the fused period (period.cpp, qp_daqp.cpp) -------------------------------------------

// The allocation QP in daqp's dense layout (what QpBuilder::build fills), in arrays owned by
// the caller: H (n x n), f (n), A (rows x n), bupper, blower, sense (bounds = n + rows).
struct QpArrays {
  double *H = nullptr, *f = nullptr, *A = nullptr, *bupper = nullptr, *blower = nullptr;
  int32_t* sense = nullptr;
  int n = kJoints, rows = 0, bounds = kJoints, equalities = 0;
};

// How a QP solve ended: allocator.allocation.backends.SolveStatus.
enum class SolveKind { kOptimal, kInfeasible, kError };

struct SolveOutcome {
  SolveKind kind = SolveKind::kError;
  int iterations = -1;
  int exitflag = 0;       // daqp's exit flag, if the solver reports one (has_exitflag)
  bool has_exitflag = false;
  bool has_x = false;     // x (n) written: optimal only (its values are still checked)
};

// A QP solver of the allocation: daqp's C library (DaqpSolver) or, through the bindings, a
// Python backend. solve() must not throw; it leaves qp's arrays unchanged.
class QpSolver {
 public:
  virtual ~QpSolver() = default;
  virtual SolveOutcome solve(const QpArrays& qp, double* x) = 0;
  // a solved-but-wrong answer was rejected: do not warm-start from it (OsqpBackend.discard)
  virtual void discard() {}
};

// daqp_quadprog (daqp's C API) on the builder's arrays, as daqp.solve(H, f, A, bupper,
// blower, sense, **settings) calls it: a fresh setup and solve per call, the active set
// written into a copy of sense (daqp's Python API writes into the caller's). Exit flag 1 is
// optimal, -1 infeasible, anything else an error (DaqpBackend's mapping).
class DaqpSolver : public QpSolver {
 public:
  DaqpSolver();  // daqp's default settings (those of daqp.solve's keywords)
  ~DaqpSolver() override;
  DaqpSolver(const DaqpSolver&) = delete;
  DaqpSolver& operator=(const DaqpSolver&) = delete;
  // A daqp.solve keyword setting (primal_tol, iter_limit, ...): false if `name` is not a
  // field of daqp's settings or an integer field gets a non-integer value (the caller
  // then uses daqp's Python API, which raises or converts as daqp does).
  bool set(const char* name, double value, bool integer);
  SolveOutcome solve(const QpArrays& qp, double* x) override;

 private:
  struct Settings;
  Settings* settings_;
  std::vector<int> sense_;
  std::vector<double> lam_;
};

// AllocationStatus members, in the order of the bindings' table.
enum class AllocationCode { kOptimal, kOk, kSaturated, kInfeasible, kSolverError, kOverrun };
// What Allocation.detail says (the bindings format the text as allocator/ does).
enum class DetailCode { kNone, kNonFiniteWrench, kNonFiniteSolution, kViolation, kOverrun,
                        kExitflag, kSolver };

struct AllocationResult {
  AllocationCode status = AllocationCode::kOk;
  DetailCode detail = DetailCode::kNone;
  int iterations = 0;
  int exitflag = 0;           // kExitflag's
  double solve_time = 0.0;    // [s]
  double residual = 0.0;      // ||C^T (tau - tau_ff) - F||, finite
  double violation = 0.0;     // of an optimal answer, else 0
  double detail_value = 0.0;  // kViolation: the violation; kOverrun: the budget [s]
  double wrench[3] = {0, 0, 0};  // kNonFiniteWrench: the wrench as given
  double solver_time = 0.0;   // [s] the QP solver's call alone, if profiled
};

struct AllocatorOptions {
  bool qp = false;
  bool time_budget = false;       // check the overrun
  double budget = 0.0;            // [s]
  double violation_tolerance = 0.0;
};

// Allocator._allocate of allocator/allocation/allocator.py on the kernels: the inputs
// bounded (sanitize), then the pinv path (Pinv), or the QP build, its solve and the numpy
// path's checks (solver status, non-finite answer, constraint violation, time budget) with
// the saturated pseudo-inverse as the fallback, the clip, the residual and the memory of
// the allocated torques. torque_prev (8) and the QP arrays are the caller's.
class Allocator {
 public:
  Allocator(const VehicleParams& v, const Pinv& pinv, const QpBuilder* qp, const AllocatorOptions& o,
            const QpArrays& arrays, double* torque_prev, double* x);
  void set_solver(QpSolver* solver) { solver_ = solver; }  // not owned; nullptr: no QP solve
  void reset();
  // profile: also time the solver's call (out.solver_time)
  void allocate(const double* jac, const double* wrench, const double* slip,
                const double* feedforward, const double* normal_load, double* torques,
                AllocationResult& out, bool profile = false);
  const QpArrays& arrays() const { return arrays_; }
  const QpBuilder* qp() const { return qp_ ? &*qp_ : nullptr; }
  const double* normal_load_static() const { return v_.normal_load_static.data(); }

 private:
  void settle(const double* jac, const double* torques, const double* ff, const double* wrench,
              AllocationResult& out) const;
  VehicleParams v_;
  Pinv pinv_;
  std::optional<QpBuilder> qp_;  // the qp mode's
  AllocatorOptions options_;
  QpArrays arrays_;
  double* torque_prev_;
  double* x_;
  QpSolver* solver_ = nullptr;
};

// -- friction estimate --------------------------------------------------------------------

// The constants and settings of allocator.estimation.friction.FrictionEstimator (read from
// one, so both backends use the same numbers).
struct FrictionParams {
  std::array<double, kJoints> inertia{};     // D_j [kg m^2]
  std::array<double, kJoints> arm{};         // r (rolling), b (steering) [m]
  std::array<double, kJoints> slip_floor{};  // the estimator's slip-ratio floors [rad/s]
  std::array<double, kCasters> axis_x{}, axis_y{};  // steering axes in L [m]
  double total_mass = 0, gravity = 0, com_height = 0;
  double mu_nominal = 0, mu_floor = 0;
  double bandwidth = 20, slip_threshold = 0.02, slip_time_constant = 0.05;
  double hold_time = 0.5, recovery_time = 0.5, margin = 0.0;
  double distrust_below = 0.0, distrust_others = 0.5;  // [-] of mu_nominal (eq. N8)
  bool use_in_qp = true;
};

struct FrictionOut {
  double* mu;        // (4)
  double* measured;  // (4)
  double* force;     // (8) (4, 2) longitudinal, lateral
  double* load;      // (4)
  bool* slipping;    // (4)
  bool* distrusted;  // (4) the wheel distrusted from the next frame (at most one)
};

// FrictionEstimator.update of allocator/estimation/friction.py: the momentum observer of
// the joints' external torques (eq. 8), the normal loads with load transfer, and the
// per-wheel mu estimate (slip: follow |f| / N; grip: lower bound; else relax to nominal).
class FrictionEstimator {
 public:
  FrictionEstimator(const VehicleParams& v, const FrictionParams& p);
  void reset();
  void command(const double* torques);  // the torques (8) applied until the next frame
  void update(const double* qdot, const double* steer, const double* jac, const double* twist,
              const double* rate_pred, const double* slip, const bool* subset, double dt,
              FrictionOut& out);
  // FrictionEstimator.pyramid_loads: the loads (4) that make a QP built on mu_pyramid N bound
  // each wheel by mu_i (1 - margin) N_i
  void pyramid_loads(const double* mu, const double* load, double mu_pyramid, double* out) const;
  const double* mu() const { return mu_; }
  const FrictionParams& params() const { return p_; }

 private:
  VehicleParams v_;
  FrictionParams p_;
  double mu_[kCasters], since_[kCasters];
  bool started_ = false;
  double momentum0_[kJoints], integral_[kJoints], external_[kJoints], rate_prev_[kJoints],
      command_[kJoints];
};

// One Controller.step on the kernels: estimator update, the naive odometry, the law and
// the allocation, writing into the caller's buffers. The estimator carries over mode
// switches (it is the caller's); law and allocator are the mode's.
struct PeriodBuffers {
  EstimateOut estimate;
  LawOut law;
  FrictionOut friction;
  double* torques;     // (8)
  double* naive_copy;  // (3) the naive mode's pose output (a copy of the naive pose)
};

class Period {
 public:
  // friction: the friction estimate (carried over mode switches, like the estimator); with
  // friction_in_qp its mu_i (1 - margin) bound the QP's pyramids, built on mu_pyramid
  Period(Estimator* estimator, const Law* law, Allocator* allocator, bool naive, bool uses_slip,
         FrictionEstimator* friction, bool friction_in_qp, double mu_pyramid)
      : estimator_(estimator), law_(law), allocator_(allocator), naive_(naive), uses_slip_(uses_slip),
        friction_(friction), friction_in_qp_(friction_in_qp), mu_pyramid_(mu_pyramid) {}
  // q, qdot (8), dt [s], the reference pose, velocity, acceleration (3 each) in W; the naive
  // odometry's pose (3) is advanced in place. Inputs are not checked. stamps (if given):
  // the clock [s] after the estimator, the law and the allocation (bench/bench_controller.py).
  void step(const double* q, const double* qdot, double dt, const double* ref_pose,
            const double* ref_velocity, const double* ref_acceleration, double* naive_pose,
            PeriodBuffers& out, AllocationResult& allocation, double* stamps = nullptr);
  bool naive() const { return naive_; }

 private:
  Estimator* estimator_;
  const Law* law_;
  Allocator* allocator_;
  bool naive_, uses_slip_;
  FrictionEstimator* friction_;
  bool friction_in_qp_;
  double mu_pyramid_;
};

// time.perf_counter's clock (CLOCK_MONOTONIC) [s]
double seconds();

// pinv.min_norm_torques then pinv.saturate: the fallback of a failed QP (and, with zero
// torques, of a non-finite wrench); returns whether the allocated part was scaled.
bool saturated_min_norm(const double* jac, const double* wrench, const double* feedforward,
                        const double* limits, double* torques);
bool saturated_feedforward(const double* feedforward, const double* limits, double* torques);

}  // namespace pcv
