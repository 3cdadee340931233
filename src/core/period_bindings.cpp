// allocator._core's fused period: _core.Allocator (Allocator._allocate on the kernels, the
// QP solved by daqp's C library) and _core.Period (one Controller.step in one call).
//
// The per-period path uses numpy's C API directly: the inputs are read where they are
// (exactly numpy.ndarray, float64, C-contiguous: anything else declines, and the Python
// checks of allocator/control/period.py convert or raise their typed errors), and the
// result is built here: its arrays with PyArray_SimpleNew, its named tuples (PeriodOutput,
// Estimate, ControlOutput, Allocation, registered once by allocator/control/compiled.py)
// filled as tuple subclasses, its enum members and strings shared.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <cmath>
#include <limits>
#include <memory>
#include <string>
#include <utility>

#include "bindings.hpp"
#include "core.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace {

constexpr int kStatuses = 6;  // pcv::AllocationCode

// The result types, registered once (never freed: they outlive every period).
struct Results {
  nb::object period, estimate, control, allocation, friction;  // the named tuple classes
  nb::object status[kStatuses];                      // AllocationStatus members, AllocationCode order
  nb::object empty = nb::str(""), non_finite_solution = nb::str("non-finite solution");
};
Results* results = nullptr;

const Results& registered() {
  if (!results) throw std::runtime_error("allocator._core: result types not registered (import allocator.control.compiled)");
  return *results;
}

// -- numpy arrays -------------------------------------------------------------------------

// a, if it is exactly numpy.ndarray of float64 in native order, C-contiguous and aligned, of
// shape (rows,) (cols = 0) or (rows, cols); else nullptr
PyArrayObject* doubles(PyObject* o, npy_intp rows, npy_intp cols = 0) {
  if (Py_TYPE(o) != &PyArray_Type) return nullptr;
  auto* a = reinterpret_cast<PyArrayObject*>(o);
  if (PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_ISCARRAY_RO(a) || !PyArray_ISNOTSWAPPED(a)) return nullptr;
  if (cols == 0) return PyArray_NDIM(a) == 1 && PyArray_DIM(a, 0) == rows ? a : nullptr;
  return PyArray_NDIM(a) == 2 && PyArray_DIM(a, 0) == rows && PyArray_DIM(a, 1) == cols ? a : nullptr;
}

const double* bounded(PyObject* o, npy_intp n, double bound) {  // finite within +-bound
  PyArrayObject* a = doubles(o, n);
  if (!a) return nullptr;
  const double* d = static_cast<const double*>(PyArray_DATA(a));
  for (npy_intp k = 0; k < n; ++k)
    if (!(std::abs(d[k]) <= bound)) return nullptr;  // also NaN and +-inf
  return d;
}

// an output array of the caller's: as doubles(), and writeable; else TypeError naming it
double* writeable(nb::handle h, const char* name, npy_intp rows, npy_intp cols = 0) {
  PyArrayObject* a = doubles(h.ptr(), rows, cols);
  if (!a || !PyArray_ISWRITEABLE(a)) {
    const std::string shape = cols ? "(" + std::to_string(rows) + ", " + std::to_string(cols) + ")"
                                   : "(" + std::to_string(rows) + ",)";
    throw nb::type_error((std::string(name) + ": must be a writeable C-contiguous float64 array of shape " + shape).c_str());
  }
  return static_cast<double*>(PyArray_DATA(a));
}

int32_t* writeable_int32(nb::handle h, const char* name, npy_intp n) {
  PyObject* o = h.ptr();
  auto* a = reinterpret_cast<PyArrayObject*>(o);
  if (Py_TYPE(o) != &PyArray_Type || PyArray_TYPE(a) != NPY_INT32 || !PyArray_ISCARRAY(a) ||
      !PyArray_ISNOTSWAPPED(a) || PyArray_NDIM(a) != 1 || PyArray_DIM(a, 0) != n)
    throw nb::type_error((std::string(name) + ": must be a writeable int32 array of shape (" + std::to_string(n) + ",)").c_str());
  return static_cast<int32_t*>(PyArray_DATA(a));
}

// owns a reference until released
struct Ref {
  PyObject* p = nullptr;
  Ref() = default;
  explicit Ref(PyObject* o) : p(o) {
    if (!o) throw nb::python_error();
  }
  Ref(const Ref&) = delete;
  Ref& operator=(const Ref&) = delete;
  Ref& operator=(Ref&& o) noexcept {
    std::swap(p, o.p);
    return *this;
  }
  ~Ref() { Py_XDECREF(p); }
  PyObject* release() {
    PyObject* o = p;
    p = nullptr;
    return o;
  }
  template <class T = double>
  T* data() const { return static_cast<T*>(PyArray_DATA(reinterpret_cast<PyArrayObject*>(p))); }
};

PyObject* new_array(npy_intp rows, npy_intp cols = 0, int type = NPY_DOUBLE) {
  npy_intp dims[2] = {rows, cols};
  return PyArray_SimpleNew(cols ? 2 : 1, dims, type);
}

// an instance of the named tuple class `type` holding `items` (references stolen)
template <size_t N>
PyObject* named_tuple(const nb::object& type, Ref (&items)[N]) {
  auto* t = reinterpret_cast<PyTypeObject*>(type.ptr());
  PyObject* out = t->tp_alloc(t, static_cast<Py_ssize_t>(N));
  if (!out) throw nb::python_error();
  for (size_t k = 0; k < N; ++k) PyTuple_SET_ITEM(out, static_cast<Py_ssize_t>(k), items[k].release());
  return out;
}

PyObject* borrowed(const nb::object& o) {
  Py_INCREF(o.ptr());
  return o.ptr();
}

// -- QP solvers -----------------------------------------------------------------------------

// A Python function in place of daqp's C library (another QP backend, a daqp.solve with
// settings the C call does not take, a test's fake): solve() -> (kind, iterations, detail)
// with kind 0 optimal (it wrote x), 1 infeasible, 2 error, 3 optimal without a usable x;
// it reads the QP from (and writes x into) the arrays it shares with the Allocator.
struct PythonSolver final : pcv::QpSolver {
  nb::object solve_fn, discard_fn;
  nb::object detail;
  std::unique_ptr<nb::python_error> pending;  // raised by solve_fn: re-raised after the period

  pcv::SolveOutcome solve(const pcv::QpArrays&, double*) override {
    pcv::SolveOutcome out;
    try {
      nb::object answer = solve_fn();
      const int kind = nb::cast<int>(answer[0]);
      out.iterations = nb::cast<int>(answer[1]);
      detail = nb::borrow(answer[2]);
      out.kind = kind == 1 ? pcv::SolveKind::kInfeasible
                           : (kind == 0 || kind == 3 ? pcv::SolveKind::kOptimal : pcv::SolveKind::kError);
      out.has_x = kind == 0;
    } catch (nb::python_error& e) {
      pending = std::make_unique<nb::python_error>(std::move(e));
      detail = nb::str("solver raised");
    } catch (nb::cast_error&) {
      detail = nb::str("solver: not a (kind, iterations, detail) answer");
    }
    return out;
  }
  void discard() override {
    if (discard_fn.is_valid() && !discard_fn.is_none()) {
      try {
        discard_fn();
      } catch (nb::python_error& e) {
        if (!pending) pending = std::make_unique<nb::python_error>(std::move(e));
      }
    }
  }
  void raise_pending() {
    if (pending) {
      nb::python_error error = std::move(*pending);
      pending.reset();
      throw error;
    }
  }
};

// -- _core.Allocator ---------------------------------------------------------------------

struct PyAllocator {
  std::unique_ptr<pcv::Allocator> core;
  pcv::DaqpSolver daqp;
  PythonSolver python;
  nb::object keep[8];  // the shared arrays: torque_prev, H, f, A, bupper, blower, sense, x
  nb::object mode, backend;
  double fallback_x[pcv::kJoints] = {0};

  PyObject* detail(const pcv::AllocationResult& r) const {
    const Results& res = registered();
    switch (r.detail) {
      case pcv::DetailCode::kNone:
        return borrowed(res.empty);
      case pcv::DetailCode::kNonFiniteSolution:
        return borrowed(res.non_finite_solution);
      case pcv::DetailCode::kNonFiniteWrench: {  // f"non-finite wrench {wrench.tolist()}: ..."
        Ref list(PyList_New(3));
        for (int a = 0; a < 3; ++a) PyList_SET_ITEM(list.p, a, PyFloat_FromDouble(r.wrench[a]));
        return PyUnicode_FromFormat("non-finite wrench %R: no torque allocated", list.p);
      }
      case pcv::DetailCode::kViolation: {  // f"constraint violation {violation:.3g}"
        Ref value(PyFloat_FromDouble(r.detail_value)), spec(PyUnicode_FromString(".3g"));
        Ref text(PyObject_Format(value.p, spec.p));
        return PyUnicode_FromFormat("constraint violation %U", text.p);
      }
      case pcv::DetailCode::kOverrun: {  // f"solve exceeded {budget * 1e6:.0f} us"
        Ref value(PyFloat_FromDouble(r.detail_value * 1e6)), spec(PyUnicode_FromString(".0f"));
        Ref text(PyObject_Format(value.p, spec.p));
        return PyUnicode_FromFormat("solve exceeded %U us", text.p);
      }
      case pcv::DetailCode::kExitflag:
        return PyUnicode_FromFormat("daqp exitflag %d", r.exitflag);
      case pcv::DetailCode::kSolver:
        break;
    }
    if (python.detail.is_valid() && PyUnicode_Check(python.detail.ptr())) return borrowed(python.detail);
    return borrowed(res.empty);
  }

  // Allocation(torques, mode, backend, status, iterations, solve_time, residual, violation,
  // detail); torques' reference is stolen
  PyObject* allocation(const pcv::AllocationResult& r, Ref& torques) const {
    const Results& res = registered();
    Ref items[9] = {};
    items[0].p = torques.release();
    items[1].p = borrowed(mode);
    items[2].p = borrowed(backend);
    items[3].p = borrowed(res.status[static_cast<int>(r.status)]);
    items[4] = Ref(PyLong_FromLong(r.iterations));
    items[5] = Ref(PyFloat_FromDouble(r.solve_time));
    items[6] = Ref(PyFloat_FromDouble(r.residual));
    items[7] = Ref(PyFloat_FromDouble(r.violation));
    items[8] = Ref(detail(r));
    return named_tuple(res.allocation, items);
  }
};

template <class T>
using Arr = nb::ndarray<T, nb::c_contig, nb::device::cpu>;

const double* input(const Arr<const double>& a, const char* name, size_t rows, size_t cols = 0) {
  const bool ok = cols ? a.ndim() == 2 && a.shape(0) == rows && a.shape(1) == cols
                       : a.ndim() == 1 && a.shape(0) == rows;
  if (!ok) throw nb::value_error((std::string(name) + ": wrong shape").c_str());
  return a.data();
}

void make_allocator(PyAllocator* self, nb::handle vehicle, nb::handle pinv, nb::handle qp,
                    nb::handle torque_prev, nb::handle arrays, nb::handle time_budget,
                    double violation_tolerance, nb::handle mode, nb::handle backend,
                    nb::handle solve, nb::handle discard, nb::handle daqp_settings) {
  new (self) PyAllocator();
  self->mode = nb::borrow(mode);
  self->backend = nb::borrow(backend);
  pcv::AllocatorOptions options;
  options.time_budget = !time_budget.is_none();
  options.budget = options.time_budget ? nb::cast<double>(time_budget) : 0.0;
  options.violation_tolerance = violation_tolerance;
  double* prev = writeable(torque_prev, "torque_prev", pcv::kJoints);
  self->keep[0] = nb::borrow(torque_prev);
  pcv::QpArrays a;
  const pcv::QpBuilder* builder = nullptr;
  double* x = self->fallback_x;
  if (!qp.is_none()) {
    builder = &nb::cast<const pcv::QpBuilder&>(qp);
    a.rows = builder->rows();
    a.bounds = builder->bounds();
    a.equalities = builder->equalities();
    if (nb::len(arrays) != 7) throw nb::value_error("arrays: must be (H, f, A, bupper, blower, sense, x)");
    a.H = writeable(arrays[0], "H", pcv::kJoints, pcv::kJoints);
    a.f = writeable(arrays[1], "f", pcv::kJoints);
    a.A = writeable(arrays[2], "A", a.rows, pcv::kJoints);
    a.bupper = writeable(arrays[3], "bupper", a.bounds);
    a.blower = writeable(arrays[4], "blower", a.bounds);
    a.sense = writeable_int32(arrays[5], "sense", a.bounds);
    x = writeable(arrays[6], "x", pcv::kJoints);
    for (int k = 0; k < 7; ++k) self->keep[k + 1] = nb::borrow(arrays[k]);
  }
  self->core = std::make_unique<pcv::Allocator>(vehicle_params(vehicle), nb::cast<const pcv::Pinv&>(pinv),
                                                builder, options, a, prev, x);
  if (builder) {
    if (!solve.is_none()) {
      self->python.solve_fn = nb::borrow(solve);
      self->python.discard_fn = nb::borrow(discard);
      self->core->set_solver(&self->python);
    } else {
      for (auto item : nb::cast<nb::dict>(daqp_settings)) {
        const std::string name = nb::cast<std::string>(item.first);
        PyObject* value = item.second.ptr();
        const bool integer = PyLong_CheckExact(value);
        if (!(integer || PyFloat_CheckExact(value)) ||
            !self->daqp.set(name.c_str(), nb::cast<double>(item.second), integer))
          throw nb::value_error(("daqp_settings: the C call does not take " + name).c_str());
      }
      self->core->set_solver(&self->daqp);
    }
  }
}

// True if daqp's C call takes every setting as daqp.solve would (known names, int or
// float values of the right kind); else the settings go to daqp's Python API.
bool daqp_takes(nb::dict settings) {
  pcv::DaqpSolver probe;
  for (auto item : settings) {
    if (!PyUnicode_Check(item.first.ptr())) return false;
    PyObject* value = item.second.ptr();
    const bool integer = PyLong_CheckExact(value);
    if (!(integer || PyFloat_CheckExact(value))) return false;
    const double number = PyFloat_CheckExact(value) ? PyFloat_AS_DOUBLE(value) : PyLong_AsDouble(value);
    if (PyErr_Occurred()) {
      PyErr_Clear();
      return false;
    }
    if (integer && std::abs(number) > 2147483647.0) return false;
    if (!probe.set(nb::cast<std::string>(item.first).c_str(), number, integer)) return false;
  }
  return true;
}

// -- _core.FrictionEstimator --------------------------------------------------------------

struct PyFriction {
  std::unique_ptr<pcv::FrictionEstimator> core;
};

// the constants and settings of a numpy FrictionEstimator (allocator/estimation/friction.py)
void make_friction(PyFriction* self, nb::handle vehicle, nb::handle estimator) {
  new (self) PyFriction();
  pcv::FrictionParams p;
  auto get = [](nb::handle o, const char* name) { return nb::cast<double>(o.attr(name)); };
  auto vector = [](nb::handle o, const char* name, int k) { return nb::cast<double>(o.attr(name)[k]); };
  for (int j = 0; j < pcv::kJoints; ++j) {
    p.inertia[j] = vector(estimator, "inertia", j);
    p.arm[j] = vector(estimator, "contact_arm", j);
    p.slip_floor[j] = vector(estimator, "slip_floor", j);
  }
  nb::object axis = estimator.attr("axis");
  for (int i = 0; i < pcv::kCasters; ++i) {
    p.axis_x[i] = nb::cast<double>(axis[nb::make_tuple(i, 0)]);
    p.axis_y[i] = nb::cast<double>(axis[nb::make_tuple(i, 1)]);
  }
  p.total_mass = get(vehicle, "total_mass");
  p.gravity = get(vehicle, "gravity");
  p.com_height = get(vehicle, "com_height");
  p.mu_nominal = get(estimator, "mu_nominal");
  p.mu_floor = get(estimator, "mu_floor");
  nb::object config = estimator.attr("config");
  p.bandwidth = get(config, "observer_bandwidth");
  p.slip_threshold = get(config, "slip_threshold");
  p.slip_time_constant = get(config, "slip_time_constant");
  p.hold_time = get(config, "hold_time");
  p.recovery_time = get(config, "recovery_time");
  p.margin = get(config, "margin");
  p.distrust_below = get(config, "distrust_below");
  p.distrust_others = get(config, "distrust_others");
  p.use_in_qp = nb::cast<bool>(config.attr("use_in_qp"));
  self->core = std::make_unique<pcv::FrictionEstimator>(vehicle_params(vehicle), p);
}

// -- _core.Period --------------------------------------------------------------------------

struct PyPeriod {
  nb::object keep_estimator, keep_law, keep_allocator, keep_friction;
  PyAllocator* allocator;
  std::unique_ptr<pcv::Period> core;
  double max_rate, min_period, max_period;

  // Controller.step's fast path: None (nothing changed) unless every input is what the
  // Python checks (allocator.validation) accept unchanged: q, qdot exactly numpy.ndarray,
  // float64 in native order, C-contiguous, shape (8,), finite (qdot within +-max_rate); dt
  // a float in [min_period, max_period]; reference a tuple (or a tuple subclass that unpacks
  // as one) of three such (3,) arrays. Else the PeriodOutput.
  nb::object step(nb::handle q_in, nb::handle qdot_in, nb::handle dt_in, nb::handle reference,
                  nb::handle naive_pose_in) {
    return run(q_in, qdot_in, dt_in, reference, naive_pose_in, nullptr);
  }

  // step() with the clock read between its stages: (PeriodOutput or None, (checks,
  // estimator, law, allocation, of it the QP solver's call, result) [s])
  nb::object profiled(nb::handle q_in, nb::handle qdot_in, nb::handle dt_in, nb::handle reference,
                      nb::handle naive_pose_in) {
    double stamps[6] = {pcv::seconds(), 0, 0, 0, 0, 0};
    nb::object out = run(q_in, qdot_in, dt_in, reference, naive_pose_in, stamps);
    const double end = pcv::seconds();
    if (out.is_none()) return nb::make_tuple(out, nb::none());
    return nb::make_tuple(out, nb::make_tuple(stamps[1] - stamps[0], stamps[2] - stamps[1],
                                              stamps[3] - stamps[2], stamps[4] - stamps[3], stamps[5],
                                              end - stamps[4]));
  }

  // stamps: [0] the start; written: [1] after the checks, [2] estimator, [3] law, [4] allocation,
  // [5] the solver's time
  nb::object run(nb::handle q_in, nb::handle qdot_in, nb::handle dt_in, nb::handle reference,
                 nb::handle naive_pose_in, double* stamps) {
    if (!PyFloat_Check(dt_in.ptr())) return nb::none();
    const double dt = PyFloat_AS_DOUBLE(dt_in.ptr());
    if (!(min_period <= dt && dt <= max_period)) return nb::none();
    PyObject* ref = reference.ptr();
    if (!PyTuple_Check(ref) || PyTuple_GET_SIZE(ref) != 3 || Py_TYPE(ref)->tp_iter != PyTuple_Type.tp_iter)
      return nb::none();
    constexpr double finite = std::numeric_limits<double>::max();
    const double* q = bounded(q_in.ptr(), pcv::kJoints, finite);
    const double* qdot = q ? bounded(qdot_in.ptr(), pcv::kJoints, max_rate) : nullptr;
    const double* ref_pose = qdot ? bounded(PyTuple_GET_ITEM(ref, 0), 3, finite) : nullptr;
    const double* ref_velocity = ref_pose ? bounded(PyTuple_GET_ITEM(ref, 1), 3, finite) : nullptr;
    const double* ref_acceleration = ref_velocity ? bounded(PyTuple_GET_ITEM(ref, 2), 3, finite) : nullptr;
    if (!ref_acceleration) return nb::none();
    double* naive_pose = writeable(naive_pose_in, "naive_pose", 3);
    if (stamps) stamps[1] = pcv::seconds();

    const Results& res = registered();
    Ref twist(new_array(3)), twist_naive(new_array(3)), pose(new_array(3)), slip(new_array(8)),
        subset(new_array(8, 0, NPY_BOOL)), predicted(new_array(8)), jacobian(new_array(8, 3)),
        wrench(new_array(3)), feedforward(new_array(8)), acceleration(new_array(3)),
        pose_error(new_array(3)), torques(new_array(8)), mu(new_array(4)), measured(new_array(4)),
        force(new_array(4, 2)), load(new_array(4)), slipping(new_array(4, 0, NPY_BOOL)),
        distrusted(new_array(4, 0, NPY_BOOL));
    const bool naive = core->naive();
    Ref naive_copy(naive ? new_array(3) : (Py_INCREF(pose.p), pose.p));
    pcv::PeriodBuffers out;
    out.estimate.twist = twist.data();
    out.estimate.twist_naive = twist_naive.data();
    out.estimate.pose = pose.data();
    out.estimate.slip = slip.data();
    out.estimate.subset = subset.data<bool>();
    out.estimate.joint_rate_pred = predicted.data();
    out.estimate.jacobian = jacobian.data();
    out.law.wrench = wrench.data();
    out.law.feedforward = feedforward.data();
    out.law.acceleration = acceleration.data();
    out.law.pose_error = pose_error.data();
    out.torques = torques.data();
    out.naive_copy = naive_copy.data();
    out.friction.mu = mu.data();
    out.friction.measured = measured.data();
    out.friction.force = force.data();
    out.friction.load = load.data();
    out.friction.slipping = slipping.data<bool>();
    out.friction.distrusted = distrusted.data<bool>();
    pcv::AllocationResult allocation;
    core->step(q, qdot, dt, ref_pose, ref_velocity, ref_acceleration, naive_pose, out, allocation,
               stamps ? stamps + 2 : nullptr);
    if (stamps) stamps[5] = allocation.solver_time;
    allocator->python.raise_pending();

    PyObject* twist_out = naive ? twist_naive.p : twist.p;  // the law's feedback
    Py_INCREF(twist_out);
    Ref period[7];
    period[0].p = (Py_INCREF(torques.p), torques.p);
    period[1].p = naive_copy.release();
    period[2].p = twist_out;
    {
      Ref e[10];
      e[0].p = twist.release();
      e[1].p = twist_naive.release();
      e[2].p = pose.release();
      e[3].p = slip.release();
      e[4].p = subset.release();
      e[5] = Ref(PyFloat_FromDouble(out.estimate.variance));
      e[6] = Ref(PyFloat_FromDouble(out.estimate.noise_variance));
      e[7].p = (Py_INCREF(out.estimate.consensus ? Py_True : Py_False), out.estimate.consensus ? Py_True : Py_False);
      e[8].p = predicted.release();
      e[9].p = jacobian.release();
      period[3].p = named_tuple(res.estimate, e);
    }
    {
      Ref c[4];
      c[0].p = wrench.release();
      c[1].p = feedforward.release();
      c[2].p = acceleration.release();
      c[3].p = pose_error.release();
      period[4].p = named_tuple(res.control, c);
    }
    period[5].p = allocator->allocation(allocation, torques);
    {
      Ref f[6];
      f[0].p = mu.release();
      f[1].p = measured.release();
      f[2].p = force.release();
      f[3].p = load.release();
      f[4].p = slipping.release();
      f[5].p = distrusted.release();
      period[6].p = named_tuple(res.friction, f);
    }
    return nb::steal(named_tuple(res.period, period));
  }
};

}  // namespace

void bind_period(nb::module_& m) {
  if (_import_array() < 0) throw nb::python_error();

  m.def(
      "register_results",
      [](nb::handle period, nb::handle estimate, nb::handle control, nb::handle allocation, nb::tuple statuses,
         nb::handle friction) {
        if (nb::len(statuses) != kStatuses) throw nb::value_error("statuses: must have 6 members");
        for (nb::handle t : {period, estimate, control, allocation, friction})
          if (!PyType_Check(t.ptr()) || !PyType_IsSubtype(reinterpret_cast<PyTypeObject*>(t.ptr()), &PyTuple_Type))
            throw nb::type_error("register_results: the result types must be named tuple classes");
        if (!results) results = new Results();
        results->period = nb::borrow(period);
        results->estimate = nb::borrow(estimate);
        results->control = nb::borrow(control);
        results->allocation = nb::borrow(allocation);
        results->friction = nb::borrow(friction);
        for (int k = 0; k < kStatuses; ++k) results->status[k] = nb::borrow(statuses[k]);
      },
      "period_output"_a, "estimate"_a, "control_output"_a, "allocation"_a, "statuses"_a,
      "friction_estimate"_a,
      "The result classes the fused period builds (PeriodOutput, Estimate, ControlOutput, "
      "Allocation), the AllocationStatus members in the order optimal, ok, saturated, "
      "fallback_infeasible, fallback_solver_error, fallback_overrun, and FrictionEstimate.");

  nb::class_<PyFriction>(m, "FrictionEstimator",
                         "FrictionEstimator.update in C++ (run by _core.Period); holds the observer and the estimate.")
      .def("__init__", &make_friction, "vehicle"_a, "estimator"_a,
           "Args: a Vehicle and a numpy FrictionEstimator, whose constants and settings it takes.")
      .def("reset", [](PyFriction& self) { self.core->reset(); },
           "Forget every period: the estimate back at the nominal mu, the observer at rest.")
      .def_prop_ro(
          "mu",
          [](const PyFriction& self) {
            Ref out(new_array(4));
            std::copy(self.core->mu(), self.core->mu() + 4, out.data());
            return nb::steal(out.release());
          },
          "(4,) the current estimate mu_i [-] (a copy).");

  m.def("daqp_takes", &daqp_takes, "settings"_a,
        "True if daqp's C call takes every setting (names of daqp's settings, int or float "
        "values of the right kind) as daqp.solve would.");

  nb::class_<PyAllocator>(m, "Allocator",
                          "Allocator._allocate on the kernels: pinv, or the QP built in place and "
                          "solved by daqp's C library (or a Python solver), checks and fallbacks.")
      .def("__init__", &make_allocator, "vehicle"_a, "pinv"_a, "qp"_a.none(), "torque_prev"_a,
           "arrays"_a.none(), "time_budget"_a.none(), "violation_tolerance"_a, "mode"_a, "backend"_a,
           "solve"_a.none() = nb::none(), "discard"_a.none() = nb::none(), "daqp_settings"_a = nb::dict(),
           "Args: a Vehicle, a _core.Pinv, a _core.QpBuilder (None: the pinv mode), torque_prev "
           "(8,) (shared: the smoothing term's memory), arrays = (H, f, A, bupper, blower, sense, "
           "x) the QP arrays it fills and solves (shared; None in the pinv mode), the time budget "
           "[s] or None, the violation tolerance, the Allocation's mode and backend, a Python "
           "solve() -> (kind, iterations, detail) and discard() in place of daqp's C library "
           "(None: daqp, with daqp_settings).")
      .def("reset", [](PyAllocator& self) { self.core->reset(); },
           "Forget the previous torques (zeros into torque_prev) and the remembered slip.")
      .def(
          "allocate",
          [](PyAllocator& self, Arr<const double> jac, Arr<const double> wrench, Arr<const double> slip,
             Arr<const double> feedforward, nb::handle normal_load) {
            const double* j = input(jac, "jac", 8, 3);
            const double* w = input(wrench, "wrench", 3);
            const double* s = input(slip, "slip", 8);
            const double* ff = input(feedforward, "feedforward", 8);
            const double* load = self.core->normal_load_static();
            Arr<const double> loads;
            if (!normal_load.is_none()) {
              loads = nb::cast<Arr<const double>>(normal_load);
              load = input(loads, "normal_load", 4);
            }
            Ref torques(new_array(8));
            pcv::AllocationResult result;
            self.core->allocate(j, w, s, ff, load, torques.data(), result);
            self.python.raise_pending();
            return nb::steal(self.allocation(result, torques));
          },
          "jac"_a, "wrench"_a, "slip"_a, "feedforward"_a, "normal_load"_a.none() = nb::none(),
          "The Allocation of C (8, 3), wrench (3,), slip (8,), feedforward (8,) and the wheel "
          "normal loads (4,) (None: the static ones), values unchecked.");

  nb::class_<PyPeriod>(m, "Period", "One Controller.step in one call: checks, estimator, law, allocation.")
      .def(
          "__init__",
          [](PyPeriod* self, nb::handle estimator, nb::handle law, nb::handle allocator, bool naive,
             bool uses_slip, double max_rate, double min_period, double max_period, nb::handle friction,
             bool friction_in_qp, double mu_pyramid) {
            new (self) PyPeriod();
            self->keep_estimator = nb::borrow(estimator);
            self->keep_law = nb::borrow(law);
            self->keep_allocator = nb::borrow(allocator);
            self->keep_friction = nb::borrow(friction);
            self->allocator = &nb::cast<PyAllocator&>(allocator);
            self->core = std::make_unique<pcv::Period>(
                &nb::cast<PyEstimator&>(estimator), &nb::cast<const PyLaw&>(law), self->allocator->core.get(),
                naive, uses_slip, nb::cast<PyFriction&>(friction).core.get(), friction_in_qp, mu_pyramid);
            self->max_rate = max_rate;
            self->min_period = min_period;
            self->max_period = max_period;
          },
          "estimator"_a, "law"_a, "allocator"_a, "naive"_a, "uses_slip"_a, "max_rate"_a, "min_period"_a,
          "max_period"_a, "friction"_a, "friction_in_qp"_a, "mu_pyramid"_a,
          "A _core.Estimator (carried over mode switches), the mode's _core.Law and _core.Allocator; "
          "naive: feed back the naive odometry; uses_slip: the allocator gets the slip ratios; "
          "the fast path's bounds (|qdot| <= max_rate, dt in [min_period, max_period]); a "
          "_core.FrictionEstimator (carried over mode switches); friction_in_qp: its estimate "
          "bounds the QP's pyramids, built on mu_pyramid.")
      .def("step", &PyPeriod::step, "q"_a.none(), "qdot"_a.none(), "dt"_a.none(), "reference"_a.none(),
           "naive_pose"_a.none(),
           "Controller.step(q, qdot, dt, reference) advancing naive_pose (3,) in place: the "
           "PeriodOutput, or None if an input is not what the Python checks accept unchanged "
           "(then nothing has changed).")
      .def("step_profiled", &PyPeriod::profiled, "q"_a.none(), "qdot"_a.none(), "dt"_a.none(),
           "reference"_a.none(), "naive_pose"_a.none(),
           "step() timing its stages: (PeriodOutput or None, None or the seconds of (checks, "
           "estimator, law, allocation, of it the QP solver's call, result objects)).");
}
