// allocator._core: nanobind bindings of the compiled control core (core.hpp).
//
// Every kernel reads numpy float64 arrays and writes into preallocated ones (no
// allocation per call). Shapes are checked: a wrong shape raises ValueError naming the
// argument; a wrong dtype, a non-contiguous or read-only output raises TypeError.
// Values are not checked (like the numpy kernels' unchecked paths).
// Parameters are read once from the package's public objects (Vehicle,
// EstimatorConfig, Gains, QpWeights) by attribute, so the kernels do not depend on
// where those classes live inside the package.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <string>

#include "bindings.hpp"
#include "core.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace {

template <class T>
using Arr = nb::ndarray<T, nb::c_contig, nb::device::cpu>;
using In = Arr<const double>;
using Out = Arr<double>;

template <class A>
void check_shape(const A& a, const char* name, std::initializer_list<size_t> shape) {
  bool ok = a.ndim() == shape.size();
  size_t k = 0;
  for (size_t n : shape) {
    if (ok && a.shape(k) != n) ok = false;
    ++k;
  }
  if (ok) return;
  auto text = [](auto dims, size_t count) {  // as numpy prints shapes: (8,), (8, 3)
    std::string s = "(";
    for (size_t i = 0; i < count; ++i) s += (i ? ", " : "") + std::to_string(dims(i));
    return s + (count == 1 ? ",)" : ")");
  };
  std::vector<size_t> want(shape);
  const std::string message = std::string(name) + ": must have shape " +
                              text([&](size_t i) { return want[i]; }, want.size()) + ". Got: " +
                              text([&](size_t i) { return a.shape(i); }, a.ndim());
  throw nb::value_error(message.c_str());
}

template <class T, class A>
T* data(A& a, const char* name, std::initializer_list<size_t> shape) {
  check_shape(a, name, shape);
  return a.data();
}

double number(nb::handle obj, const char* name) { return nb::cast<double>(obj.attr(name)); }
double item(nb::handle seq, size_t i) { return nb::cast<double>(seq[i]); }

}  // namespace

pcv::VehicleParams vehicle_params(nb::handle v) {
  pcv::VehicleParams p;
  p.wheel_radius = number(v, "wheel_radius");
  p.caster_offset = number(v, "caster_offset");
  p.caster_distance = number(v, "caster_distance");
  nb::object angles = v.attr("caster_angles");
  if (nb::len(angles) != pcv::kCasters) throw nb::value_error("vehicle.caster_angles: must have 4 entries");
  for (int i = 0; i < pcv::kCasters; ++i) p.caster_angles[i] = item(angles, i);
  nb::object inertias = v.attr("inertias");
  p.chassis_mass = number(inertias, "chassis_mass");
  p.chassis_izz = item(inertias.attr("chassis_moment"), 2);
  p.link_mass = number(v, "steer_link_mass");
  p.link_izz = item(inertias.attr("steer_link_moment"), 2);
  p.wheel_mass = number(v, "wheel_mass");
  nb::object wheel = inertias.attr("wheel_moment");
  p.wheel_axle = item(wheel, 1);
  p.wheel_diam = item(wheel, 2);
  if (item(wheel, 0) != p.wheel_diam)
    throw nb::value_error("vehicle: the closed-form dynamics needs an axisymmetric wheel (Ixx == Izz)");
  nb::object torque_max = v.attr("torque_max");
  for (int j = 0; j < pcv::kJoints; ++j) {
    p.torque_max[j] = item(torque_max, j);
    const bool roll = j % 2 == 0;
    p.viscous[j] = number(v, roll ? "roll_viscous" : "steer_viscous");
    p.coulomb[j] = number(v, roll ? "roll_coulomb" : "steer_coulomb");
  }
  p.coulomb_smoothing = number(v, "coulomb_smoothing");
  p.mu = number(v, "mu");
  p.counts_per_rev = number(v, "counts_per_rev");
  nb::object loads = v.attr("normal_load_static");
  for (int i = 0; i < pcv::kCasters; ++i) p.normal_load_static[i] = item(loads, i);
  return p;
}

namespace {

// the package's public default of a settings class, e.g. allocator.EstimatorConfig()
nb::object default_of(nb::handle given, const char* cls) {
  if (!given.is_none()) return nb::borrow(given);
  return nb::module_::import_("allocator").attr(cls)();
}

// Python's ``x or fallback`` for an optional positive number
double or_else(nb::handle obj, const char* name, double fallback) {
  nb::object value = obj.attr(name);
  if (value.is_none()) return fallback;
  const double x = nb::cast<double>(value);
  return x != 0.0 ? x : fallback;
}

void pose_of(nb::handle pose, double* out) {
  if (pose.is_none()) {
    out[0] = out[1] = out[2] = 0.0;
    return;
  }
  if (nb::len(pose) != 3) throw nb::value_error("pose: must have 3 entries (x, y, psi)");
  for (int k = 0; k < 3; ++k) out[k] = item(pose, k);
}

// a new numpy array holding a copy of values
nb::object new_array(std::initializer_list<size_t> shape, const double* values) {
  size_t n = 1;
  for (size_t s : shape) n *= s;
  double* buf = new double[n];
  std::copy(values, values + n, buf);
  nb::capsule owner(buf, [](void* p) noexcept { delete[] static_cast<double*>(p); });
  return nb::cast(nb::ndarray<nb::numpy, double>(buf, shape.size(), shape.begin(), owner),
                  nb::rv_policy::move);
}

// EstimatorConfig's MIN_WINDOW_TIME and MAX_WINDOW_TIME [s]
constexpr double kMinWindowTime = 0.01, kMaxWindowTime = 1.0;
// EstimatorConfig's HOLD_WINDOWS: the default hold_time in spans of a window set in time
constexpr double kHoldWindows = 4.0;

void make_estimator(PyEstimator* self, nb::handle vehicle, nb::handle config_in, nb::handle pose_in) {
  const pcv::VehicleParams v = vehicle_params(vehicle);
  nb::object config = default_of(config_in, "EstimatorConfig");
  pcv::EstimatorParams e;
  e.length_scale = or_else(config, "length_scale", v.caster_distance);
  e.min_volume = number(config, "min_volume");
  e.consensus_factor = number(config, "consensus_factor");
  const double quantization = 2.0 * 3.141592653589793 / v.counts_per_rev / std::sqrt(12.0);
  const double roll_noise = or_else(config, "roll_angle_noise", quantization);
  nb::object window = config.attr("window");
  if (window.is_none()) {  // SlipEstimator.window_time: set in time from the resolution
    e.window = 0;
    double span = std::sqrt(2.0) * v.wheel_radius * roll_noise;
    span /= number(config, "window_speed_noise");
    e.window_time = std::min(std::max(span, kMinWindowTime), kMaxWindowTime);
  } else {
    e.window = nb::cast<int>(window);
  }
  const double steer_noise = or_else(config, "steer_angle_noise", quantization);
  const double roll_floor = number(config, "roll_slip_floor");
  const double steer_floor = number(config, "steer_slip_floor");
  for (int j = 0; j < pcv::kJoints; ++j) {
    e.angle_noise[j] = j % 2 == 0 ? roll_noise : steer_noise;
    e.slip_floor[j] = j % 2 == 0 ? roll_floor : steer_floor;
  }
  e.rate_noise_floor = number(config, "rate_noise_floor");
  e.slip_max = number(config, "slip_max");
  e.spike_gate = number(config, "spike_gate");
  nb::object hold = config.attr("hold_time");  // None: SlipEstimator.hold_time's default
  const bool coarse = e.window == 0 && e.window_time > kMinWindowTime;  // lengthened window
  e.hold_time = hold.is_none() ? (coarse ? kHoldWindows * e.window_time : 0.0)
                               : nb::cast<double>(hold);
  e.hold_gate = number(config, "hold_gate");
  e.hold_growth = number(config, "hold_growth");
  e.hold_cap = number(config, "hold_cap");
  nb::object smooth = config.attr("smooth_rates");  // None: SlipEstimator.smooth_rates
  e.smooth_rates = smooth.is_none() ? coarse : nb::cast<bool>(smooth);
  e.wheel_order = config.attr("subset_order").equal(nb::str("wheels"));
  double pose[3];
  pose_of(pose_in, pose);
  new (self) PyEstimator(v, e, pose);
}

void make_law(PyLaw* self, nb::handle vehicle, nb::handle gains_in, bool friction_compensation) {
  const pcv::VehicleParams v = vehicle_params(vehicle);
  nb::object gains = default_of(gains_in, "Gains");
  double kp[3], kd[3];
  for (int k = 0; k < 3; ++k) {
    kp[k] = item(gains.attr("kp"), k);
    kd[k] = item(gains.attr("kd"), k);
  }
  new (self) PyLaw(v, kp, kd, friction_compensation);
}

void make_qp(pcv::QpBuilder* self, nb::handle vehicle, nb::handle weights_in, nb::handle mu,
             nb::handle gain) {
  const pcv::VehicleParams v = vehicle_params(vehicle);
  nb::object w = default_of(weights_in, "QpWeights");
  pcv::QpWeightsParams p;
  nb::object tracking = w.attr("tracking");
  p.hard_equality = tracking.is_none();
  p.tracking = p.hard_equality ? 0.0 : nb::cast<double>(tracking);
  p.effort = number(w, "effort");
  p.slip = number(w, "slip");
  p.smoothing = number(w, "smoothing");
  p.friction_faces = nb::cast<int>(w.attr("friction_faces"));
  p.mu_slip = number(w, "mu_slip");
  p.torque_limits = nb::cast<bool>(w.attr("torque_limits"));
  p.slip_memory = number(w, "slip_memory");
  p.mu = mu.is_none() ? v.mu : nb::cast<double>(mu);
  p.null_space_reference = number(w, "null_space_reference");
  if (!gain.is_none()) {  // else AllocatorConfig's default null_space_gain
    if (nb::len(gain) != 2) throw nb::value_error("null_space_gain: must have 2 entries");
    p.gain_roll = item(gain, 0);
    p.gain_steer = item(gain, 1);
  }
  new (self) pcv::QpBuilder(v, p);
}

}  // namespace

// Law.compute / Law.compute_at: the arguments checked in order, the steering angles given
// (4,) or taken from the joint positions q (8,: steer_k = q[2k+1])
void law_compute(const PyLaw& self, In ref_pose, In ref_velocity, In ref_acceleration, In pose,
                 In twist, In steer_or_q, bool from_q, In joint_rate, Out wrench, Out feedforward,
                 Out acceleration, Out pose_error) {
  pcv::LawOut out;
  const double* rp = data<const double>(ref_pose, "ref_pose", {3});
  const double* rv = data<const double>(ref_velocity, "ref_velocity", {3});
  const double* ra = data<const double>(ref_acceleration, "ref_acceleration", {3});
  const double* p = data<const double>(pose, "pose", {3});
  const double* t = data<const double>(twist, "twist", {3});
  double steer_of_q[pcv::kCasters];
  const double* steer;
  if (from_q) {
    const double* q = data<const double>(steer_or_q, "q", {8});
    for (int k = 0; k < pcv::kCasters; ++k) steer_of_q[k] = q[2 * k + 1];
    steer = steer_of_q;
  } else {
    steer = data<const double>(steer_or_q, "steer", {4});
  }
  const double* jr = data<const double>(joint_rate, "joint_rate", {8});
  out.wrench = data<double>(wrench, "wrench", {3});
  out.feedforward = data<double>(feedforward, "feedforward", {8});
  out.acceleration = data<double>(acceleration, "acceleration", {3});
  out.pose_error = data<double>(pose_error, "pose_error", {3});
  self.compute(rp, rv, ra, p, t, steer, jr, out);
}

NB_MODULE(_core, m) {
  // Kernels hold no Python references of their own (the fused period's hold the kernels and
  // arrays they were built of, _core.Allocator its Python solver if any); instances
  // still referenced from module globals when the interpreter exits (a test module's cached
  // controller) are not leaks of ours: do not report them.
  nb::set_leak_warnings(false);
  m.doc() =
      "Compiled control core of pcv-allocator (C++17, nanobind): the estimator update, the "
      "reduced dynamics in closed form, the computed-torque law, the pinv allocation and the "
      "QP build; and the fused period (Allocator, Period: one call per Controller.step, the QP "
      "solved by daqp's C library). The numpy implementation is the reference "
      "(tests/compiled/). Kernels write into preallocated float64 arrays.";

  bind_period(m);  // the fused period (period_bindings.cpp)
  bind_wire(m);    // the wire fast path (wire_codec.cpp)

  m.def("integrate_pose",
        [](Out pose, In twist, double dt) {
          pcv::integrate_pose(data<double>(pose, "pose", {3}), data<const double>(twist, "twist", {3}), dt);
        },
        "pose"_a.noconvert(), "twist"_a, "dt"_a,
        "odometry.integrate_pose: advances pose (3,) in place by the body twist (3,) held for dt [s].");
  m.def("sanitize",
        [](In wrench, In slip, In feedforward, Out wrench_out, Out slip_out, Out feedforward_out) {
          return pcv::sanitize(data<const double>(wrench, "wrench", {3}), data<const double>(slip, "slip", {8}),
                               data<const double>(feedforward, "feedforward", {8}),
                               data<double>(wrench_out, "wrench_out", {3}), data<double>(slip_out, "slip_out", {8}),
                               data<double>(feedforward_out, "feedforward_out", {8}));
        },
        "wrench"_a, "slip"_a, "feedforward"_a, "wrench_out"_a.noconvert(), "slip_out"_a.noconvert(),
        "feedforward_out"_a.noconvert(),
        "Allocator's _sanitize into the outputs; returns False if the wrench is not finite (then "
        "wrench_out is zero).");
  m.def("settle",
        [](In jac, In torques, In feedforward, In wrench, In limits, Out torque_prev) {
          const double* j = data<const double>(jac, "jac", {8, 3});
          const double* t = data<const double>(torques, "torques", {8});
          const double* ff = data<const double>(feedforward, "feedforward", {8});
          const double* w = data<const double>(wrench, "wrench", {3});
          pcv::remember(t, ff, data<const double>(limits, "limits", {8}),
                        data<double>(torque_prev, "torque_prev", {8}));
          return pcv::residual(j, t, ff, w);
        },
        "jac"_a, "torques"_a, "feedforward"_a, "wrench"_a, "limits"_a, "torque_prev"_a.noconvert(),
        "The end of an allocation: writes torque_prev = torques - feedforward (Allocator._remember) "
        "and returns the residual ||C^T (torques - feedforward) - wrench|| (inf or NaN only for "
        "absurd feedforwards).");
  m.def("clip_torques",
        [](In x, In feedforward, In limits, Out torques) {
          pcv::clip_torques(data<const double>(x, "x", {8}), data<const double>(feedforward, "feedforward", {8}),
                            data<const double>(limits, "limits", {8}), data<double>(torques, "torques", {8}));
        },
        "x"_a, "feedforward"_a, "limits"_a, "torques"_a.noconvert(),
        "torques = clip(x + feedforward, -limits, limits): the QP's answer as motor torques.");

  nb::class_<PyEstimator>(m, "Estimator",
                          "SlipEstimator.estimate in C++; holds the window and the pose.")
      .def("__init__",
           [](PyEstimator* self, nb::handle vehicle, nb::handle config, nb::handle pose) {
             make_estimator(self, vehicle, config, pose);
           },
           "vehicle"_a, "config"_a = nb::none(), "pose"_a = nb::none(),
           "Args: a Vehicle, an EstimatorConfig (None: defaults), the initial pose (x, y, psi).")
      .def("estimate",
           [](PyEstimator& self, In q, In qdot, double dt, bool integrate, Out twist, Out twist_naive,
              Out pose, Out slip, Arr<bool> subset, Out joint_rate_pred, Out jacobian, Out info) {
             const double* qp = data<const double>(q, "q", {8});
             const double* qdp = data<const double>(qdot, "qdot", {8});
             pcv::EstimateOut out;
             out.twist = data<double>(twist, "twist", {3});
             out.twist_naive = data<double>(twist_naive, "twist_naive", {3});
             out.pose = data<double>(pose, "pose", {3});
             out.slip = data<double>(slip, "slip", {8});
             out.subset = data<bool>(subset, "subset", {8});
             out.joint_rate_pred = data<double>(joint_rate_pred, "joint_rate_pred", {8});
             out.jacobian = data<double>(jacobian, "jacobian", {8, 3});
             double* inf = data<double>(info, "info", {3});
             if (!(dt > 0.0)) throw nb::value_error("dt: must be > 0");
             self.estimate(qp, qdp, dt, integrate, out);
             inf[0] = out.variance;
             inf[1] = out.noise_variance;
             inf[2] = out.consensus ? 1.0 : 0.0;
             return out.subset_index;
           },
           "q"_a, "qdot"_a, "dt"_a, "integrate"_a, "twist"_a.noconvert(), "twist_naive"_a.noconvert(),
           "pose"_a.noconvert(), "slip"_a.noconvert(), "subset"_a.noconvert(),
           "joint_rate_pred"_a.noconvert(), "jacobian"_a.noconvert(), "info"_a.noconvert(),
           "One encoder frame (q, qdot (8,), dt [s]); advances the pose if integrate. Writes "
           "twist, twist_naive, pose (3,), slip (8,), subset (8,) bool, joint_rate_pred (8,), "
           "jacobian (8, 3) and info = (variance, noise_variance, consensus); returns the "
           "index of the chosen subset in subset_masks().")
      .def("reset",
           [](PyEstimator& self, nb::handle pose) {
             double p[3];
             pose_of(pose, p);
             self.reset(p);
           },
           "pose"_a = nb::none(), "Restart at pose, forgetting past frames.")
      .def(
          "distrust",
          [](PyEstimator& self, Arr<bool> wheels) {
            self.distrust(data<bool>(wheels, "wheels", {pcv::kCasters}));
          },
          "wheels"_a.noconvert(),
          "From the next frame the joints of wheels (4,) bool rank as held ones (eq. N8).")
      .def_prop_rw(
          "pose", [](const PyEstimator& self) { return new_array({3}, self.pose()); },
          [](PyEstimator& self, nb::handle pose) {
            double p[3];
            pose_of(pose, p);
            self.set_pose(p);
          },
          "The integrated pose (x, y, psi) (a copy).")
      .def_prop_ro("frames", &PyEstimator::frames, "Frames held in the window.")
      .def_prop_ro("span", &PyEstimator::span, "Time covered by the window [s] (unrounded).")
      .def_prop_ro(
          "hold_factors",
          [](const PyEstimator& self) { return new_array({pcv::kCasters}, self.hold_factors()); },
          "Each wheel's current hold in multiples of hold_time (4,) (a copy).")
      .def_prop_ro(
          "feedforward_rates",
          [](const PyEstimator& self) { return new_array({pcv::kJoints}, self.feedforward_rates()); },
          "The last frame's joint rates for the friction feedforward (8,) [rad/s] (a copy): the "
          "window's if smooth_rates, else the frame's.")
      .def_prop_ro("smooth_rates", [](const PyEstimator& self) { return self.params().smooth_rates; },
                   "Whether feedforward_rates are the window's (EstimatorConfig.smooth_rates, resolved).")
      .def_prop_ro(
          "window",
          [](const PyEstimator& self) -> nb::object {
            const int window = self.params().window;
            return window > 0 ? nb::cast(window) : nb::none();
          },
          "Frames of the window, None if it is set in time (window_time).")
      .def_prop_ro(
          "window_time",
          [](const PyEstimator& self) -> nb::object {
            const auto& p = self.params();
            return p.window > 0 ? nb::none() : nb::cast(p.window_time);
          },
          "The window's span when set in time [s], else None.")
      .def_static(
          "subset_masks",
          []() {
            const auto& masks = pcv::Estimator::subset_masks();
            bool* buf = new bool[pcv::kSubsets * pcv::kJoints];
            for (int p = 0; p < pcv::kSubsets; ++p)
              for (int j = 0; j < pcv::kJoints; ++j) buf[p * pcv::kJoints + j] = masks[p][j];
            nb::capsule owner(buf, [](void* ptr) noexcept { delete[] static_cast<bool*>(ptr); });
            size_t shape[2] = {pcv::kSubsets, pcv::kJoints};
            return nb::cast(nb::ndarray<nb::numpy, bool>(buf, 2, shape, owner), nb::rv_policy::move);
          },
          "(163, 8) bool: the subsets in order (M = 8 first, lexicographic within M).");

  nb::class_<pcv::Dynamics>(m, "Dynamics", "Reduced dynamics A, B in closed form, caster masses included.")
      .def("__init__",
           [](pcv::Dynamics* self, nb::handle vehicle) { new (self) pcv::Dynamics(vehicle_params(vehicle)); },
           "vehicle"_a)
      .def("compute",
           [](const pcv::Dynamics& self, In steer, In twist, Out A, Out B) {
             self.compute(data<const double>(steer, "steer", {4}), data<const double>(twist, "twist", {3}),
                          data<double>(A, "A", {3, 3}), data<double>(B, "B", {3}));
           },
           "steer"_a, "twist"_a, "A"_a.noconvert(), "B"_a.noconvert(),
           "A (3, 3) and B (3,) of eq. (12) at steering angles (4,) and body twist (3,).");

  nb::class_<PyLaw>(m, "Law", "ComputedTorqueLaw in C++ (closed-form dynamics).")
      .def("__init__",
           [](PyLaw* self, nb::handle vehicle, nb::handle gains, bool friction) {
             make_law(self, vehicle, gains, friction);
           },
           "vehicle"_a, "gains"_a = nb::none(), "friction_compensation"_a = true)
      .def("compute",
           [](const PyLaw& self, In ref_pose, In ref_velocity, In ref_acceleration, In pose, In twist,
              In steer, In joint_rate, Out wrench, Out feedforward, Out acceleration, Out pose_error) {
             law_compute(self, ref_pose, ref_velocity, ref_acceleration, pose, twist, steer, false,
                         joint_rate, wrench, feedforward, acceleration, pose_error);
           },
           "ref_pose"_a, "ref_velocity"_a, "ref_acceleration"_a, "pose"_a, "twist"_a, "steer"_a,
           "joint_rate"_a, "wrench"_a.noconvert(), "feedforward"_a.noconvert(),
           "acceleration"_a.noconvert(), "pose_error"_a.noconvert(),
           "F = A nudot_cmd + B (3,), feedforward M_f(qdot) (8,), the commanded body "
           "acceleration (3,) and the pose error (3,).")
      .def("compute_at",
           [](const PyLaw& self, In ref_pose, In ref_velocity, In ref_acceleration, In pose, In twist,
              In q, In joint_rate, Out wrench, Out feedforward, Out acceleration, Out pose_error) {
             law_compute(self, ref_pose, ref_velocity, ref_acceleration, pose, twist, q, true,
                         joint_rate, wrench, feedforward, acceleration, pose_error);
           },
           "ref_pose"_a, "ref_velocity"_a, "ref_acceleration"_a, "pose"_a, "twist"_a, "q"_a,
           "joint_rate"_a, "wrench"_a.noconvert(), "feedforward"_a.noconvert(),
           "acceleration"_a.noconvert(), "pose_error"_a.noconvert(),
           "compute() with the steering angles taken from the joint positions q (8,).");

  nb::class_<pcv::Pinv>(m, "Pinv", "The pinv allocation: (C^T)^+ F + limited N K_1 S, saturated.")
      .def("__init__",
           [](pcv::Pinv* self, nb::handle vehicle, nb::handle gain) {
             double k_roll = 1.0, k_steer = 0.1;  // AllocatorConfig's default
             if (!gain.is_none()) {
               if (nb::len(gain) != 2) throw nb::value_error("null_space_gain: must have 2 entries");
               k_roll = item(gain, 0);
               k_steer = item(gain, 1);
             }
             new (self) pcv::Pinv(vehicle_params(vehicle), k_roll, k_steer);
           },
           "vehicle"_a, "null_space_gain"_a = nb::none())
      .def("allocate",
           [](const pcv::Pinv& self, In jac, In wrench, In slip, In feedforward, Out torques) {
             return self.allocate(data<const double>(jac, "jac", {8, 3}), data<const double>(wrench, "wrench", {3}),
                                  data<const double>(slip, "slip", {8}),
                                  data<const double>(feedforward, "feedforward", {8}),
                                  data<double>(torques, "torques", {8}));
           },
           "jac"_a, "wrench"_a, "slip"_a, "feedforward"_a, "torques"_a.noconvert(),
           "Writes the torques (8,) (feedforward included); returns 1 if saturated, else 0.");

  nb::class_<pcv::QpBuilder>(m, "QpBuilder",
                             "The allocation QP in daqp's dense form, filled in place.")
      .def("__init__",
           [](pcv::QpBuilder* self, nb::handle vehicle, nb::handle weights, nb::handle mu,
              nb::handle null_space_gain) { make_qp(self, vehicle, weights, mu, null_space_gain); },
           "vehicle"_a, "weights"_a = nb::none(), "mu"_a = nb::none(),
           "null_space_gain"_a = nb::none())
      .def_prop_ro("rows", &pcv::QpBuilder::rows, "Rows of A: pyramid faces, then 3 equalities if hard.")
      .def_prop_ro("bounds", &pcv::QpBuilder::bounds, "Entries of bupper, blower, sense: 8 + rows.")
      .def_prop_ro("inequalities", &pcv::QpBuilder::inequalities)
      .def_prop_ro("equalities", &pcv::QpBuilder::equalities)
      .def_prop_ro("sigma", [](const pcv::QpBuilder& self) { return new_array({4}, self.sigma()); },
                   "Remembered wheel slip magnitudes (4,) (a copy).")
      .def("reset", &pcv::QpBuilder::reset, "Forget the remembered wheel slip.")
      .def("violation",
           [](const pcv::QpBuilder& self, In x, In A, In bupper, In blower) {
             const size_t rows = static_cast<size_t>(self.rows()), bounds = static_cast<size_t>(self.bounds());
             return self.violation(data<const double>(x, "x", {8}), data<const double>(A, "A", {rows, 8}),
                                   data<const double>(bupper, "bupper", {bounds}),
                                   data<const double>(blower, "blower", {bounds}));
           },
           "x"_a, "A"_a, "bupper"_a, "blower"_a,
           "QpProblem.violation of x (8,) on the arrays build() filled: the worst excess over "
           "the bounds, pyramids and equalities [N or N m], >= 0; NaN if x . x is not finite.")
      .def("build",
           [](pcv::QpBuilder& self, In jac, In wrench, In slip, In normal_load, In torque_prev,
              In feedforward, Out H, Out f, Out A, Out bupper, Out blower, Arr<int32_t> sense) {
             const size_t rows = static_cast<size_t>(self.rows()), bounds = static_cast<size_t>(self.bounds());
             self.build(data<const double>(jac, "jac", {8, 3}), data<const double>(wrench, "wrench", {3}),
                        data<const double>(slip, "slip", {8}),
                        data<const double>(normal_load, "normal_load", {4}),
                        data<const double>(torque_prev, "torque_prev", {8}),
                        data<const double>(feedforward, "feedforward", {8}), data<double>(H, "H", {8, 8}),
                        data<double>(f, "f", {8}), data<double>(A, "A", {rows, 8}),
                        data<double>(bupper, "bupper", {bounds}), data<double>(blower, "blower", {bounds}),
                        data<int32_t>(sense, "sense", {bounds}));
           },
           "jac"_a, "wrench"_a, "slip"_a, "normal_load"_a, "torque_prev"_a, "feedforward"_a,
           "H"_a.noconvert(), "f"_a.noconvert(), "A"_a.noconvert(), "bupper"_a.noconvert(),
           "blower"_a.noconvert(), "sense"_a.noconvert(),
           "Fills H (8, 8), f (8,), A (rows, 8), bupper, blower (bounds,) and sense (bounds,) int32 "
           "for daqp.solve(H, f, A, bupper, blower, sense); updates the slip memory.");
}
