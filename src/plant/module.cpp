// pcv_sim._plant: nanobind bindings of the plant kernels (plant.hpp).
//
// Arrays in are float64 (converted if needed); arrays out are preallocated by the
// caller (C-contiguous float64, writable): no allocation per call on the hot paths.
// Shapes are checked (ValueError naming the argument); values are not (the Python
// wrappers in pcv_sim/compiled_plant.py check what the reference checks).
//
// Two results must be Python's own to stay bit-identical to the reference, so the
// kernels call them back: numpy's tanh (the drive-train friction, on an (8,) array
// the kernel fills) and math.hypot (the caster heading's norm in the truth).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/tuple.h>

#include <array>
#include <cstdint>
#include <string>

#include "plant.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace {

using In = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Out = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Out2 = nb::ndarray<double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Index = nb::ndarray<const int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

template <class A>
void check_size(const A& a, const char* name, size_t n) {
  if (a.shape(0) == n) return;
  const std::string message = std::string(name) + ": must have shape (" + std::to_string(n) +
                              ",). Got: (" + std::to_string(a.shape(0)) + ",)";
  throw nb::value_error(message.c_str());
}

template <size_t N>
void check_dofs(const std::array<int64_t, N>& dofs, size_t n_dofs, const char* name) {
  for (int64_t dof : dofs)
    if (dof < 0 || static_cast<size_t>(dof) >= n_dofs)
      throw nb::value_error((std::string(name) + ": dof index out of range").c_str());
}

// A numpy (8,) float64 array owned by the kernel object (the tanh's argument and result).
struct Buffer {
  double data[plant::kJoints] = {};
  nb::object array;
  Buffer() {
    // a view of data (no owner, no copy): the kernel object outlives its use
    array = nb::cast(nb::ndarray<nb::numpy, double, nb::shape<plant::kJoints>>(data, {plant::kJoints}),
                     nb::rv_policy::reference);
  }
};

class Drivers {
 public:
  // friction: None (no friction), (viscous (8,), coulomb (8,), smoothing) for
  // viscous qdot + coulomb tanh(qdot / smoothing) with ``tanh`` (numpy's), or a callable
  // rates (8,) -> torques (8,) (any other friction model; a fresh array per call).
  Drivers(std::array<double, 8> torque_max, std::array<double, 8> slope, double watchdog_timeout,
          nb::object friction, nb::object tanh)
      : tanh_(std::move(tanh)) {
    for (int j = 0; j < plant::kJoints; ++j) {
      d_.torque_max[j] = torque_max[j];
      d_.neg_torque_max[j] = -torque_max[j];
      d_.slope[j] = slope[j];
    }
    d_.watchdog_timeout = watchdog_timeout;
    if (friction.is_none()) {
      mode_ = kNone;
    } else if (nb::isinstance<nb::tuple>(friction)) {
      auto [viscous, coulomb, smoothing] =
          nb::cast<std::tuple<std::array<double, 8>, std::array<double, 8>, double>>(friction);
      for (int j = 0; j < plant::kJoints; ++j) f_.viscous[j] = viscous[j], f_.coulomb[j] = coulomb[j];
      f_.smoothing = smoothing;
      mode_ = kCoefficients;
    } else {
      callable_ = std::move(friction);
      mode_ = kCallable;
    }
    for (int j = 0; j < plant::kJoints; ++j) dofs_[j] = j;
  }

  void reset(double stamp) { d_.reset(stamp); }
  void set_alpha(double alpha) { d_.alpha = alpha; }
  // MotorDriver.command on a checked (8,) vector; false (nothing done) if ``torque`` has
  // another shape or a non-finite entry (the caller's checks then raise the error).
  bool command(nb::ndarray<const double, nb::c_contig, nb::device::cpu> torque, double stamp) {
    if (torque.ndim() != 1 || torque.shape(0) != plant::kJoints) return false;
    const double* values = torque.data();
    for (int j = 0; j < plant::kJoints; ++j)
      if (!std::isfinite(values[j])) return false;
    d_.set_command(values, stamp);
    return true;
  }

  // MotorDriver.step_values on joint-order rates (8,): the applied torques (8,).
  std::array<double, 8> step(In joint_rate, double stamp) {
    check_size(joint_rate, "joint_rate", plant::kJoints);
    std::array<double, 8> applied;
    advance(joint_rate.data(), stamp, applied.data());
    return applied;
  }

  // The plant's hot path: joint rates gathered from the skeleton's velocities (n_dofs,)
  // by the dof map, applied torques scattered into forces (n_dofs,), zero elsewhere.
  void step_dofs(In qdot, double stamp, Out forces) {
    check_size(qdot, "qdot", n_dofs_);
    check_size(forces, "forces", n_dofs_);
    const double* v = qdot.data();
    double rate[plant::kJoints], applied[plant::kJoints];
    for (int j = 0; j < plant::kJoints; ++j) rate[j] = v[dofs_[j]];
    advance(rate, stamp, applied);
    double* f = forces.data();
    for (size_t k = 0; k < n_dofs_; ++k) f[k] = 0.0;
    for (int j = 0; j < plant::kJoints; ++j) f[dofs_[j]] = applied[j];
  }

  void map_dofs(std::array<int64_t, 8> dofs, size_t n_dofs) {
    check_dofs(dofs, n_dofs, "dofs");
    for (int j = 0; j < plant::kJoints; ++j) dofs_[j] = dofs[j];
    n_dofs_ = n_dofs;
  }

  // (saturated, back-EMF limited, watchdog tripped) since the last call (bit j: joint
  // j), then clear the last two (MotorDriver.take_flags).
  std::tuple<unsigned, unsigned, bool> take_masks() {
    std::tuple<unsigned, unsigned, bool> masks{d_.saturated, d_.limited, d_.tripped};
    d_.limited = 0;
    d_.tripped = false;
    return masks;
  }

  std::array<double, 8> motor_torque() const {
    std::array<double, 8> out;
    for (int j = 0; j < plant::kJoints; ++j) out[j] = d_.torque[j];
    return out;
  }

 private:
  enum Mode { kNone, kCoefficients, kCallable };

  void advance(const double* rate, double stamp, double* applied) {
    const bool zero = d_.watchdog(stamp);
    double loss[plant::kJoints] = {};  // x - 0.0 is x: no friction subtracts zeros
    if (mode_ == kCoefficients) {
      f_.ratios(rate, ratio_.data);
      tanh_(ratio_.array, tanh_ratio_.array);  // numpy's tanh, out= the second buffer
      f_.torques(rate, tanh_ratio_.data, loss);
    } else if (mode_ == kCallable) {
      Buffer rates;  // a fresh array: the model may keep it
      for (int j = 0; j < plant::kJoints; ++j) rates.data[j] = rate[j];
      nb::object copy = rates.array.attr("copy")();
      nb::object result = callable_(copy);
      auto torques = nb::cast<In>(result);
      check_size(torques, "friction torque", plant::kJoints);
      for (int j = 0; j < plant::kJoints; ++j) loss[j] = torques.data()[j];
    }
    d_.advance(zero, rate, loss, applied);
  }

  plant::Drivers d_;
  plant::Friction f_;
  Mode mode_ = kNone;
  nb::object tanh_, callable_;
  Buffer ratio_, tanh_ratio_;
  int64_t dofs_[plant::kJoints];
  size_t n_dofs_ = plant::kJoints;
};

class Encoders {
 public:
  Encoders(double resolution, double rate_resolution) {
    e_.resolution = resolution;
    e_.rate_resolution = rate_resolution;
    for (int j = 0; j < plant::kJoints; ++j) dofs_[j] = j;
  }

  void set_state(std::array<double, 8> offset, std::array<double, 8> last) {
    for (int j = 0; j < plant::kJoints; ++j) e_.offset[j] = offset[j], e_.last[j] = last[j];
  }

  void map_dofs(std::array<int64_t, 8> dofs, size_t n_dofs) {
    check_dofs(dofs, n_dofs, "dofs");
    for (int j = 0; j < plant::kJoints; ++j) dofs_[j] = dofs[j];
    n_dofs_ = n_dofs;
  }

  // Encoder.sample: positions (8,) in joint order, plus noise (8,) if given; writes
  // reading (2, 8): angles [rad], rates [rad/s].
  void sample(In positions, nb::object noise, Out2 reading) {
    check_size(positions, "positions", plant::kJoints);
    read(positions.data(), kIdentity, noise, reading);
  }

  // The plant's hot path: the joint angles gathered from the skeleton's positions
  // (n_dofs,) by the dof map.
  void sample_dofs(In q, nb::object noise, Out2 reading) {
    check_size(q, "q", n_dofs_);
    read(q.data(), dofs_, noise, reading);
  }

  std::tuple<std::array<double, 8>, std::array<double, 8>> state() const {
    std::array<double, 8> offset, last;
    for (int j = 0; j < plant::kJoints; ++j) offset[j] = e_.offset[j], last[j] = e_.last[j];
    return {offset, last};
  }

 private:
  static constexpr int64_t kIdentity[plant::kJoints] = {0, 1, 2, 3, 4, 5, 6, 7};

  void read(const double* q, const int64_t* dofs, nb::object noise, Out2 reading) {
    if (reading.shape(0) != 2 || reading.shape(1) != plant::kJoints)
      throw nb::value_error("reading: must have shape (2, 8)");
    double angles[plant::kJoints];
    for (int j = 0; j < plant::kJoints; ++j) angles[j] = q[dofs[j]];
    if (!noise.is_none()) {
      auto e = nb::cast<In>(noise);
      check_size(e, "noise", plant::kJoints);
      for (int j = 0; j < plant::kJoints; ++j) angles[j] = angles[j] + e.data()[j];
    }
    double* out = reading.data();
    e_.sample(angles, out, out + plant::kJoints);
  }

  plant::Encoders e_;
  int64_t dofs_[plant::kJoints];
  size_t n_dofs_ = plant::kJoints;
};

class Vehicle {
 public:
  Vehicle(std::array<std::array<double, 3>, 4> caster_axes, double caster_offset,
          double wheel_radius, std::array<int64_t, 8> joint_dofs, size_t n_dofs, nb::object hypot)
      : hypot_(std::move(hypot)), n_dofs_(n_dofs) {
    for (int i = 0; i < plant::kCasters; ++i)
      for (int k = 0; k < 3; ++k) v_.caster_axis[i][k] = caster_axes[i][k];
    v_.caster_offset = caster_offset;
    v_.wheel_radius = wheel_radius;
    check_dofs(joint_dofs, n_dofs, "joint_dofs");
    for (int j = 0; j < plant::kJoints; ++j) joint_dofs_[j] = joint_dofs[j];
    for (int i = 0; i < plant::kCasters; ++i) steer_dofs_[i] = joint_dofs[2 * i + 1];
  }

  // The wheels' contact points [(x, y)] * 4 in W [m], as the terrain models take them.
  nb::list contact_points(In q) {
    check_size(q, "q", n_dofs_);
    plant::Geometry g;
    v_.geometry(q.data(), steer_dofs_, g);
    nb::list points;
    for (int i = 0; i < plant::kCasters; ++i)
      points.append(nb::make_tuple(g.center[i][0], g.center[i][1]));
    return points;
  }

  // DartPlant.truth's values into out (42,); chassis and wheel_i: [w; v] (6,) in W.
  void truth(In q, In qdot, In chassis, In wheel_1, In wheel_2, In wheel_3, In wheel_4,
             std::array<double, 4> mu, Out out) {
    check_size(q, "q", n_dofs_);
    check_size(qdot, "qdot", n_dofs_);
    check_size(chassis, "chassis", 6);
    check_size(wheel_1, "wheel_1", 6);
    check_size(wheel_2, "wheel_2", 6);
    check_size(wheel_3, "wheel_3", 6);
    check_size(wheel_4, "wheel_4", 6);
    check_size(out, "out", plant::kTruthSize);
    plant::Geometry g;
    v_.geometry(q.data(), steer_dofs_, g);
    const double* wheels[4] = {wheel_1.data(), wheel_2.data(), wheel_3.data(), wheel_4.data()};
    auto hypot = [this](double x, double y) { return nb::cast<double>(hypot_(x, y)); };
    v_.truth(q.data(), qdot.data(), g, chassis.data(), wheels, mu.data(), joint_dofs_, hypot,
             out.data());
  }

 private:
  plant::Vehicle v_;
  nb::object hypot_;
  size_t n_dofs_;
  int64_t joint_dofs_[plant::kJoints];
  int64_t steer_dofs_[plant::kCasters];
};

// Whether sum(q_k^2), summed in order as Python's sum() of floats does, is finite (a
// non-finite or huge entry: DartPlant's divergence test).
bool finite_state(In q) {
  const double* v = q.data();
  double sum = 0.0;
  for (size_t k = 0; k < q.shape(0); ++k) sum = sum + v[k] * v[k];
  return std::isfinite(sum);
}

}  // namespace

NB_MODULE(_plant, m) {
  m.doc() = "The plant's per-step arithmetic (motor drivers, encoders, truth) in C++: "
            "bit-identical to the Python reference (pcv_sim/motor_driver.py, pcv_sim/encoder.py, "
            "pcv_sim/dart_plant.py).";

  nb::class_<Drivers>(m, "Drivers")
      .def(nb::init<std::array<double, 8>, std::array<double, 8>, double, nb::object, nb::object>(),
           "torque_max"_a, "slope"_a, "watchdog_timeout"_a, "friction"_a.none(), "tanh"_a)
      .def("reset", &Drivers::reset, "stamp"_a)
      .def("set_alpha", &Drivers::set_alpha, "alpha"_a)
      .def("command", &Drivers::command, "torque"_a, "stamp"_a)
      .def("step", &Drivers::step, "joint_rate"_a, "stamp"_a)
      .def("step_dofs", &Drivers::step_dofs, "qdot"_a, "stamp"_a, "forces"_a)
      .def("map_dofs", &Drivers::map_dofs, "dofs"_a, "n_dofs"_a)
      .def("take_masks", &Drivers::take_masks)
      .def("motor_torque", &Drivers::motor_torque);

  nb::class_<Encoders>(m, "Encoders")
      .def(nb::init<double, double>(), "resolution"_a, "rate_resolution"_a)
      .def("set_state", &Encoders::set_state, "offset"_a, "last"_a)
      .def("map_dofs", &Encoders::map_dofs, "dofs"_a, "n_dofs"_a)
      .def("sample", &Encoders::sample, "positions"_a, "noise"_a.none(), "reading"_a)
      .def("sample_dofs", &Encoders::sample_dofs, "q"_a, "noise"_a.none(), "reading"_a)
      .def("state", &Encoders::state);

  nb::class_<Vehicle>(m, "Vehicle")
      .def(nb::init<std::array<std::array<double, 3>, 4>, double, double, std::array<int64_t, 8>,
                    size_t, nb::object>(),
           "caster_axes"_a, "caster_offset"_a, "wheel_radius"_a, "joint_dofs"_a, "n_dofs"_a,
           "hypot"_a)
      .def("contact_points", &Vehicle::contact_points, "q"_a)
      .def("truth", &Vehicle::truth, "q"_a, "qdot"_a, "chassis"_a, "wheel_1"_a, "wheel_2"_a,
           "wheel_3"_a, "wheel_4"_a, "mu"_a, "out"_a);

  m.def("finite_state", &finite_state, "q"_a);
}
