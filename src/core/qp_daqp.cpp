// DaqpSolver: daqp's C API (daqp_quadprog), built from daqp's source package on PyPI
// (CMakeLists.txt), called as daqp's Python API daqp.solve calls it (daqp.pyx of the same
// version): the same problem struct, settings and result fields.
#include <cmath>
#include <cstring>
#include <string>

#include "core.hpp"

extern "C" {
#include "api.h"
}

namespace pcv {

struct DaqpSolver::Settings {
  DAQPSettings daqp;
};

DaqpSolver::DaqpSolver() : settings_(new Settings) { daqp_default_settings(&settings_->daqp); }

DaqpSolver::~DaqpSolver() { delete settings_; }

bool DaqpSolver::set(const char* name, double value, bool integer) {
  DAQPSettings& s = settings_->daqp;
  struct Real {
    const char* name;
    c_float DAQPSettings::*field;
  };
  static const Real reals[] = {
      {"primal_tol", &DAQPSettings::primal_tol},   {"dual_tol", &DAQPSettings::dual_tol},
      {"zero_tol", &DAQPSettings::zero_tol},       {"pivot_tol", &DAQPSettings::pivot_tol},
      {"progress_tol", &DAQPSettings::progress_tol}, {"fval_bound", &DAQPSettings::fval_bound},
      {"eps_prox", &DAQPSettings::eps_prox},       {"eta_prox", &DAQPSettings::eta_prox},
      {"rho_soft", &DAQPSettings::rho_soft},       {"rel_subopt", &DAQPSettings::rel_subopt},
      {"abs_subopt", &DAQPSettings::abs_subopt},   {"sing_tol", &DAQPSettings::sing_tol},
      {"refactor_tol", &DAQPSettings::refactor_tol}, {"time_limit", &DAQPSettings::time_limit},
      {"w_soft", &DAQPSettings::w_soft},
  };
  struct Integer {
    const char* name;
    int DAQPSettings::*field;
  };
  static const Integer integers[] = {
      {"cycle_tol", &DAQPSettings::cycle_tol},
      {"iter_limit", &DAQPSettings::iter_limit},
      {"eq_reduction", &DAQPSettings::eq_reduction},
      {"presolve", &DAQPSettings::presolve},
  };
  for (const Real& r : reals)
    if (std::strcmp(r.name, name) == 0) {
      s.*(r.field) = value;
      return true;
    }
  for (const Integer& i : integers)
    if (std::strcmp(i.name, name) == 0) {
      if (!integer || !(std::abs(value) <= 2147483647.0)) return false;
      s.*(i.field) = static_cast<int>(value);
      return true;
    }
  return false;
}

SolveOutcome DaqpSolver::solve(const QpArrays& qp, double* x) {
  const int m = qp.bounds, ms = qp.bounds - qp.rows;
  sense_.assign(qp.sense, qp.sense + m);  // daqp writes the active set into it
  lam_.resize(static_cast<size_t>(m > 0 ? m : 1));
  DAQPProblem problem = {qp.n,      m,          ms,           qp.H,    qp.f,
                         qp.rows ? qp.A : nullptr, qp.bupper, qp.blower, sense_.data(), nullptr,
                         0,         0};
  DAQPResult result = {x, lam_.data(), 0, 0, 0, 0, 0, 0, 0};
  DAQPSettings settings = settings_->daqp;  // daqp_quadprog may touch its settings' copy only
  daqp_quadprog(&result, &problem, &settings);
  SolveOutcome out;
  out.iterations = result.iter;
  out.exitflag = result.exitflag;
  out.has_exitflag = true;
  if (result.exitflag == 1) {
    out.kind = SolveKind::kOptimal;
    out.has_x = true;
  } else {
    out.kind = result.exitflag == -1 ? SolveKind::kInfeasible : SolveKind::kError;
  }
  return out;
}

}  // namespace pcv
