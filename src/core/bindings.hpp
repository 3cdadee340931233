// What the binding files of allocator._core share (module.cpp, period_bindings.cpp).
#pragma once

#include <nanobind/nanobind.h>

#include "core.hpp"

// the Python-bound kernel types (module.cpp binds them; the fused period takes them)
struct PyEstimator : pcv::Estimator {
  PyEstimator(const pcv::VehicleParams& v, const pcv::EstimatorParams& e, const double* pose)
      : pcv::Estimator(v, e, pose) {}
};

struct PyLaw : pcv::Law {
  using pcv::Law::Law;
};

// The vehicle's numbers from a Vehicle object (module.cpp).
pcv::VehicleParams vehicle_params(nanobind::handle vehicle);

// _core.Allocator, _core.Period and their helpers (period_bindings.cpp).
void bind_period(nanobind::module_& m);

// The wire fast path: EncoderFrame and TorqueCommand from and to bytes (wire_codec.cpp).
void bind_wire(nanobind::module_& m);
