// The fused period: Allocator (Allocator._allocate and _solve of allocator/allocation/
// allocator.py on the kernels) and Period (Controller.step of allocator/control/
// controller.py). The formulas are the numpy code's; the kernels are those of
// allocation.cpp, estimator.cpp and dynamics.cpp.
#include <algorithm>
#include <cfloat>
#include <chrono>
#include <cmath>

#include "core.hpp"

namespace pcv {

double seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

namespace {

inline double nan_to_num(double x) {
  if (std::isnan(x)) return 0.0;
  if (std::isinf(x)) return x > 0 ? DBL_MAX : -DBL_MAX;
  return x;
}

}  // namespace

Allocator::Allocator(const VehicleParams& v, const Pinv& pinv, const QpBuilder* qp,
                     const AllocatorOptions& o, const QpArrays& arrays, double* torque_prev, double* x)
    : v_(v), pinv_(pinv), options_(o), arrays_(arrays), torque_prev_(torque_prev), x_(x) {
  if (qp) qp_.emplace(*qp);
  options_.qp = qp != nullptr;
}

void Allocator::reset() {
  std::fill(torque_prev_, torque_prev_ + kJoints, 0.0);
  if (qp_) qp_->reset();
}

void Allocator::settle(const double* jac, const double* torques, const double* ff, const double* wrench,
                       AllocationResult& out) const {
  remember(torques, ff, v_.torque_max.data(), torque_prev_);
  double r = residual(jac, torques, ff, wrench);
  if (!std::isfinite(r)) {  // allocator.delivered_residual's guard (absurd feedforwards)
    double error[3];
    for (int a = 0; a < 3; ++a) {
      double delivered = 0.0;
      for (int j = 0; j < kJoints; ++j) delivered += jac[3 * j + a] * (torques[j] - ff[j]);
      error[a] = nan_to_num(delivered - wrench[a]);
    }
    r = std::min(std::hypot(error[0], error[1], error[2]), DBL_MAX);
  }
  out.residual = r;
}

void Allocator::allocate(const double* jac, const double* wrench_in, const double* slip_in,
                         const double* feedforward_in, const double* normal_load, double* torques,
                         AllocationResult& out, bool profile) {
  const double start = seconds();
  out = AllocationResult();
  const double* limits = v_.torque_max.data();
  double wrench[3], slip[kJoints], ff[kJoints];
  if (!sanitize(wrench_in, slip_in, feedforward_in, wrench, slip, ff)) {
    // a non-finite wrench: nothing to allocate, the feedforward alone
    saturated_feedforward(ff, limits, torques);
    out.status = options_.qp ? AllocationCode::kSolverError : AllocationCode::kSaturated;
    out.detail = DetailCode::kNonFiniteWrench;
    std::copy(wrench_in, wrench_in + 3, out.wrench);
  } else if (!options_.qp) {
    // the kernel bounds its inputs itself, as the ones above
    out.status = pinv_.allocate(jac, wrench_in, slip_in, feedforward_in, torques) ? AllocationCode::kSaturated
                                                                                   : AllocationCode::kOk;
  } else {
    const QpArrays& a = arrays_;
    qp_->build(jac, wrench, slip, normal_load, torque_prev_, ff, a.H, a.f, a.A, a.bupper, a.blower, a.sense);
    SolveOutcome solved;
    const double solver_start = profile ? seconds() : 0.0;
    if (solver_) solved = solver_->solve(a, x_);
    if (profile) out.solver_time = seconds() - solver_start;
    bool fail = true;
    out.iterations = solved.iterations;
    if (solved.kind != SolveKind::kOptimal) {
      out.status = solved.kind == SolveKind::kInfeasible ? AllocationCode::kInfeasible
                                                         : AllocationCode::kSolverError;
      out.detail = solved.has_exitflag ? DetailCode::kExitflag : DetailCode::kSolver;
      out.exitflag = solved.exitflag;
    } else if (!solved.has_x) {
      out.status = AllocationCode::kSolverError;
      out.detail = DetailCode::kNonFiniteSolution;
    } else {
      const double violation = qp_->violation(x_, a.A, a.bupper, a.blower);
      if (std::isnan(violation)) {
        out.status = AllocationCode::kSolverError;
        out.detail = DetailCode::kNonFiniteSolution;
      } else if (violation > options_.violation_tolerance) {
        out.status = AllocationCode::kSolverError;
        out.detail = DetailCode::kViolation;
        out.detail_value = violation;
      } else if (options_.time_budget && seconds() - start > options_.budget) {
        out.status = AllocationCode::kOverrun;
        out.detail = DetailCode::kOverrun;
        out.detail_value = options_.budget;
      } else {
        fail = false;
        clip_torques(x_, ff, limits, torques);  // solver tolerance at the bounds
        out.status = AllocationCode::kOptimal;
        out.violation = violation;
      }
    }
    if (fail) {
      if (out.status != AllocationCode::kOverrun && solver_) solver_->discard();
      saturated_min_norm(jac, wrench, ff, limits, torques);
    }
  }
  settle(jac, torques, ff, wrench, out);
  out.solve_time = seconds() - start;
}

void Period::step(const double* q, const double* qdot, double dt, const double* ref_pose,
                  const double* ref_velocity, const double* ref_acceleration, double* naive_pose,
                  PeriodBuffers& out, AllocationResult& allocation, double* stamps) {
  EstimateOut& e = out.estimate;
  estimator_->estimate(q, qdot, dt, true, e);
  if (stamps) stamps[0] = seconds();
  integrate_pose(naive_pose, e.twist_naive, dt);  // every period: modes may switch
  const double* twist = e.twist;
  const double* pose = e.pose;
  if (naive_) {
    std::copy(naive_pose, naive_pose + 3, out.naive_copy);
    twist = e.twist_naive;
    pose = out.naive_copy;
  }
  const double steer[kCasters] = {q[1], q[3], q[5], q[7]};
  law_->compute(ref_pose, ref_velocity, ref_acceleration, pose, twist, steer,
                estimator_->feedforward_rates(), out.law);
  if (stamps) stamps[1] = seconds();
  static const double kNoSlip[kJoints] = {0, 0, 0, 0, 0, 0, 0, 0};
  friction_->update(qdot, steer, e.jacobian, e.twist, e.joint_rate_pred, e.slip, e.subset, dt, out.friction);
  const double* load = allocator_->normal_load_static();
  double pyramid_load[kCasters];
  if (friction_in_qp_) {
    friction_->pyramid_loads(out.friction.mu, out.friction.load, mu_pyramid_, pyramid_load);
    load = pyramid_load;
  }
  allocator_->allocate(e.jacobian, out.law.wrench, uses_slip_ ? e.slip : kNoSlip, out.law.feedforward,
                       load, out.torques, allocation, stamps != nullptr);
  friction_->command(out.torques);
  estimator_->distrust(out.friction.distrusted);  // eq. N8: from the next frame
  if (stamps) stamps[2] = seconds();
}

}  // namespace pcv
