// allocator._core's wire fast path: the two per-period messages of each node, EncoderFrame
// and TorqueCommand (pcv_proto/pcv.proto), read and written from their bytes in one call,
// and the writer of the allocator's per-period AllocatorState (the node's state stream).
//
// Only the canonical layout is taken: the fields in field-number order, as protobuf writes
// them, each once, nothing else (no unknown field, no unpacked repeated field, bools 0 or 1,
// minimal varints), every value valid by the reader's rules (allocator/wire/fields.py) and
// the schema version the reader knows. For anything else the functions return None and the
// caller takes the protobuf codec of allocator/wire/codec.py, which stays the reference: it
// accepts, rejects and words its errors for every payload, this path only answers the
// canonical valid ones faster, with the same values (tests/wire/test_fast_codec.py and
// test_fast_state.py hold both byte for byte). The writers likewise take exactly the library's value types with numpy
// float64 / bool arrays of the right shape and valid values, and decline the rest; where they
// write, they write protobuf's bytes: the fields in field-number order, a proto3 scalar or
// string left out when it is zero or empty (+0.0 only: -0.0 is written, as protobuf does),
// a field with presence (`optional`, a message) written whenever it is set.
#include <nanobind/nanobind.h>

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>

#include "bindings.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace {

constexpr int kModes = 4;     // ControllerMode: naive, pd, pinv, qp
constexpr int kStatuses = 6;  // AllocationStatus, proto numbers 1..6
constexpr size_t kJoints = 8;
constexpr size_t kMaxName = 64;  // NAME_PATTERN: [A-Za-z0-9_.-]{1,64}

// tags: (field number << 3) | wire type (0 varint, 1 64-bit, 2 length-delimited)
constexpr uint8_t kTag1Len = 0x0a, kTag2Varint = 0x10, kTag3Double = 0x19, kTag4Len = 0x22,
                  kTag5Len = 0x2a, kTag6Len = 0x32, kTag6Varint = 0x30, kTag7Len = 0x3a;
constexpr uint8_t kVersionTag[2] = {0xa0, 0x06};  // field 100, varint
constexpr size_t kFlagsLength = 3 * (2 + kJoints);  // DriverFlags: 3 packed bool fields of 8
constexpr size_t kWheels = 4;
constexpr Py_ssize_t kStateItems = 19;  // AllocatorState's fields
constexpr Py_ssize_t kMaxReason = 256;  // [bytes] a longer fallback reason: protobuf's writer

struct Wire {
  nb::object encoder_frame, driver_flags, torque_command;  // the value classes
  nb::object allocator_state, period_timings;
  nb::object mode[kModes];                                 // ControllerMode members
  std::string mode_name[kModes];
  nb::object status[kStatuses];  // AllocationStatus members, by proto number - 1
  std::string status_name[kStatuses];
  nb::object empty = nb::str("");
  uint64_t version = 0;   // the schema version written and read
  double max_stamp = 0;   // [s] MAX_STAMP
};
Wire* wire = nullptr;

const Wire& registered() {
  if (!wire) throw std::runtime_error("allocator._core: wire types not registered (import allocator.wire)");
  return *wire;
}

bool is_name_char(uint8_t c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '.' ||
         c == '-';
}

bool is_name(const char* s, size_t n) {
  if (n < 1 || n > kMaxName) return false;
  for (size_t i = 0; i < n; ++i)
    if (!is_name_char(static_cast<uint8_t>(s[i]))) return false;
  return true;
}

bool valid_stamp(double stamp, double max_stamp) { return std::isfinite(stamp) && stamp >= 0.0 && stamp <= max_stamp; }

bool all_finite(const double* d, size_t n) {
  for (size_t k = 0; k < n; ++k)
    if (!std::isfinite(d[k])) return false;
  return true;
}

// -- reading ------------------------------------------------------------------------------

struct Reader {
  const uint8_t* at;
  const uint8_t* end;

  bool byte(uint8_t b) {
    if (at >= end || *at != b) return false;
    ++at;
    return true;
  }
  // a minimal varint of at most 10 bytes that fits 64 bits
  bool varint(uint64_t& value) {
    value = 0;
    for (int shift = 0; shift < 64; shift += 7) {
      if (at >= end) return false;
      const uint8_t b = *at++;
      if (shift == 63 && b > 1) return false;  // over 64 bits
      value |= static_cast<uint64_t>(b & 0x7f) << shift;
      if (b < 0x80) return b != 0 || shift == 0;  // minimal: no trailing zero byte
    }
    return false;
  }
  bool double_le(double& value) {
    if (end - at < 8) return false;
    std::memcpy(&value, at, 8);  // x86_64 and aarch64: little-endian, as the wire
    at += 8;
    return true;
  }
  // a length-delimited field of exactly n bytes (n < 128: a one-byte length)
  const uint8_t* bytes(size_t n) {
    if (at >= end || *at != n || static_cast<size_t>(end - at - 1) < n) return nullptr;
    const uint8_t* data = at + 1;
    at += 1 + n;
    return data;
  }
  // a name field's bytes (NAME_PATTERN; its length < 128: one byte)
  bool name(const char*& s, size_t& n) {
    if (at >= end || *at > kMaxName || static_cast<size_t>(end - at - 1) < *at) return false;
    n = *at;
    s = reinterpret_cast<const char*>(at + 1);
    at += 1 + n;
    return is_name(s, n);
  }
  bool version(uint64_t want) {
    uint64_t v = 0;
    return byte(kVersionTag[0]) && byte(kVersionTag[1]) && varint(v) && v == want && at == end;
  }
};

PyObject* new_array(int type) {
  npy_intp dims[1] = {static_cast<npy_intp>(kJoints)};
  PyObject* a = PyArray_SimpleNew(1, dims, type);
  if (!a) throw nb::python_error();
  return a;
}

PyObject* doubles_of(const uint8_t* data) {
  PyObject* a = new_array(NPY_DOUBLE);
  std::memcpy(PyArray_DATA(reinterpret_cast<PyArrayObject*>(a)), data, kJoints * sizeof(double));
  return a;
}

PyObject* bools_of(const uint8_t* data) {
  PyObject* a = new_array(NPY_BOOL);
  std::memcpy(PyArray_DATA(reinterpret_cast<PyArrayObject*>(a)), data, kJoints);
  return a;
}

// an instance of the named tuple class `type` of `n` items (references stolen; on a failure
// of any, all are released)
PyObject* named_tuple(const nb::object& type, PyObject* const* items, Py_ssize_t n) {
  auto* t = reinterpret_cast<PyTypeObject*>(type.ptr());
  PyObject* out = nullptr;
  bool ok = true;
  for (Py_ssize_t k = 0; k < n; ++k) ok = ok && items[k];
  if (ok) out = t->tp_alloc(t, n);
  if (!out) {
    for (Py_ssize_t k = 0; k < n; ++k) Py_XDECREF(items[k]);
    throw nb::python_error();
  }
  for (Py_ssize_t k = 0; k < n; ++k) PyTuple_SET_ITEM(out, k, items[k]);
  return out;
}

bool packed_bools(Reader& r, uint8_t tag, const uint8_t*& data) {
  if (!r.byte(tag) || !(data = r.bytes(kJoints))) return false;
  for (size_t k = 0; k < kJoints; ++k)
    if (data[k] > 1) return false;
  return true;
}

bool packed_doubles(Reader& r, uint8_t tag, const uint8_t*& data) {
  if (!r.byte(tag) || !(data = r.bytes(kJoints * sizeof(double)))) return false;
  double values[kJoints];
  std::memcpy(values, data, sizeof(values));
  return all_finite(values, kJoints);
}

bool bytes_payload(nb::handle payload, const uint8_t*& data, Py_ssize_t& size) {
  if (!PyBytes_CheckExact(payload.ptr())) return false;
  data = reinterpret_cast<const uint8_t*>(PyBytes_AS_STRING(payload.ptr()));
  size = PyBytes_GET_SIZE(payload.ptr());
  return true;
}

nb::object decode_encoder_frame(nb::handle payload) {
  const Wire& w = registered();
  const uint8_t* data;
  Py_ssize_t size;
  if (!bytes_payload(payload, data, size)) return nb::none();
  Reader r{data, data + size};
  const char* vehicle;
  size_t vehicle_size;
  uint64_t seq;
  double stamp;
  const uint8_t *positions, *rates, *saturated, *back_emf, *watchdog;
  if (!(r.byte(kTag1Len) && r.name(vehicle, vehicle_size) && r.byte(kTag2Varint) && r.varint(seq) &&
        r.byte(kTag3Double) && r.double_le(stamp) && valid_stamp(stamp, w.max_stamp) &&
        packed_doubles(r, kTag4Len, positions) && packed_doubles(r, kTag5Len, rates) && r.byte(kTag6Len) &&
        r.byte(kFlagsLength) && packed_bools(r, kTag1Len, saturated) && packed_bools(r, 0x12, back_emf) &&
        packed_bools(r, 0x1a, watchdog) && r.version(w.version)))
    return nb::none();
  PyObject* flags[3] = {bools_of(saturated), bools_of(back_emf), bools_of(watchdog)};
  PyObject* driver_flags = named_tuple(w.driver_flags, flags, 3);
  PyObject* items[6] = {PyUnicode_FromStringAndSize(vehicle, static_cast<Py_ssize_t>(vehicle_size)),
                        PyLong_FromUnsignedLongLong(seq),
                        PyFloat_FromDouble(stamp),
                        doubles_of(positions),
                        doubles_of(rates),
                        driver_flags};
  return nb::steal(named_tuple(w.encoder_frame, items, 6));
}

nb::object decode_torque_command(nb::handle payload) {
  const Wire& w = registered();
  const uint8_t* data;
  Py_ssize_t size;
  if (!bytes_payload(payload, data, size)) return nb::none();
  Reader r{data, data + size};
  const char *vehicle, *mode;
  size_t vehicle_size, mode_size;
  uint64_t seq, status;
  double stamp;
  const uint8_t* torques;
  // a fallback reason (field 7, UTF-8) is left to protobuf's reader: a fallback's command
  if (!(r.byte(kTag1Len) && r.name(vehicle, vehicle_size) && r.byte(kTag2Varint) && r.varint(seq) &&
        r.byte(kTag3Double) && r.double_le(stamp) && valid_stamp(stamp, w.max_stamp) &&
        packed_doubles(r, kTag4Len, torques) && r.byte(kTag5Len) && r.name(mode, mode_size) &&
        r.byte(kTag6Varint) && r.varint(status) && status >= 1 && status <= kStatuses && r.version(w.version)))
    return nb::none();
  int m = 0;
  while (m < kModes && w.mode_name[m].compare(0, std::string::npos, mode, mode_size) != 0) ++m;
  if (m == kModes) return nb::none();
  PyObject* items[7] = {PyUnicode_FromStringAndSize(vehicle, static_cast<Py_ssize_t>(vehicle_size)),
                        PyLong_FromUnsignedLongLong(seq),
                        PyFloat_FromDouble(stamp),
                        doubles_of(torques),
                        w.mode[m].inc_ref().ptr(),
                        w.status[status - 1].inc_ref().ptr(),
                        w.empty.inc_ref().ptr()};
  return nb::steal(named_tuple(w.torque_command, items, 7));
}

// -- writing ------------------------------------------------------------------------------

struct Writer {
  uint8_t buffer[1024];  // the largest state: 493 bytes and a reason of kMaxReason (3 + 256)
  size_t n = 0;

  void byte(uint8_t b) { buffer[n++] = b; }
  void varint(uint64_t v) {
    while (v >= 0x80) {
      buffer[n++] = static_cast<uint8_t>(v | 0x80);
      v >>= 7;
    }
    buffer[n++] = static_cast<uint8_t>(v);
  }
  void raw(const void* data, size_t size) {
    std::memcpy(buffer + n, data, size);
    n += size;
  }
  void string(uint8_t tag, const char* s, size_t size) {  // size <= 64
    byte(tag);
    byte(static_cast<uint8_t>(size));
    raw(s, size);
  }
  void version(uint64_t v) {
    raw(kVersionTag, 2);
    varint(v);
  }
  // a proto3 double field (a tag of `tag_size` bytes): left out when +0.0, as protobuf does
  void implicit_double(const uint8_t* tag, size_t tag_size, double d) {
    uint64_t bits;
    std::memcpy(&bits, &d, 8);
    if (bits == 0) return;
    raw(tag, tag_size);
    raw(&d, 8);
  }
  nb::object bytes() const {
    PyObject* b = PyBytes_FromStringAndSize(reinterpret_cast<const char*>(buffer), static_cast<Py_ssize_t>(n));
    if (!b) throw nb::python_error();
    return nb::steal(b);
  }
};

// the ASCII of a str that is a valid name (NAME_PATTERN); nullptr otherwise
const char* name_of(PyObject* o, Py_ssize_t& size) {
  if (!PyUnicode_Check(o) || !PyUnicode_IS_ASCII(o)) return nullptr;
  size = PyUnicode_GET_LENGTH(o);
  const char* s = reinterpret_cast<const char*>(PyUnicode_1BYTE_DATA(o));
  return is_name(s, static_cast<size_t>(size)) ? s : nullptr;
}

// exactly ndarray, (size,), C-contiguous, native byte order
PyArrayObject* array_of(PyObject* o, int type, size_t size = kJoints) {
  if (Py_TYPE(o) != &PyArray_Type) return nullptr;
  auto* a = reinterpret_cast<PyArrayObject*>(o);
  if (PyArray_TYPE(a) != type || !PyArray_ISCARRAY_RO(a) || !PyArray_ISNOTSWAPPED(a) || PyArray_NDIM(a) != 1 ||
      PyArray_DIM(a, 0) != static_cast<npy_intp>(size))
    return nullptr;
  return a;
}

// the (size,) finite float64 array's values; nullptr for any other object
const double* finite_doubles(PyObject* o, size_t size = kJoints) {
  PyArrayObject* a = array_of(o, NPY_DOUBLE, size);
  if (!a) return nullptr;
  const auto* d = static_cast<const double*>(PyArray_DATA(a));
  return all_finite(d, size) ? d : nullptr;
}

bool seq_of(PyObject* o, uint64_t& seq) {
  if (!PyLong_CheckExact(o)) return false;
  seq = PyLong_AsUnsignedLongLong(o);
  if (seq == static_cast<uint64_t>(-1) && PyErr_Occurred()) {  // negative or over 64 bits
    PyErr_Clear();
    return false;
  }
  return true;
}

bool stamp_of(PyObject* o, double max_stamp, double& stamp) {
  if (!PyFloat_Check(o)) return false;
  stamp = PyFloat_AS_DOUBLE(o);
  return valid_stamp(stamp, max_stamp);
}

void packed_doubles(Writer& out, uint8_t tag, const double* d) {
  out.byte(tag);
  out.byte(kJoints * sizeof(double));
  out.raw(d, kJoints * sizeof(double));
}

nb::object encode_encoder_frame(nb::handle value) {
  const Wire& w = registered();
  PyObject* v = value.ptr();
  if (Py_TYPE(v) != reinterpret_cast<PyTypeObject*>(w.encoder_frame.ptr())) return nb::none();
  PyObject* flags = PyTuple_GET_ITEM(v, 5);
  if (Py_TYPE(flags) != reinterpret_cast<PyTypeObject*>(w.driver_flags.ptr())) return nb::none();
  Py_ssize_t vehicle_size;
  const char* vehicle = name_of(PyTuple_GET_ITEM(v, 0), vehicle_size);
  uint64_t seq;
  double stamp;
  const double* positions = finite_doubles(PyTuple_GET_ITEM(v, 3));
  const double* rates = finite_doubles(PyTuple_GET_ITEM(v, 4));
  const uint8_t* bools[3];
  for (int k = 0; k < 3; ++k) {
    PyArrayObject* a = array_of(PyTuple_GET_ITEM(flags, k), NPY_BOOL);
    bools[k] = a ? static_cast<const uint8_t*>(PyArray_DATA(a)) : nullptr;
  }
  if (!vehicle || !seq_of(PyTuple_GET_ITEM(v, 1), seq) || !stamp_of(PyTuple_GET_ITEM(v, 2), w.max_stamp, stamp) ||
      !positions || !rates || !bools[0] || !bools[1] || !bools[2])
    return nb::none();
  Writer out;
  out.string(kTag1Len, vehicle, static_cast<size_t>(vehicle_size));
  out.byte(kTag2Varint);
  out.varint(seq);
  out.byte(kTag3Double);
  out.raw(&stamp, 8);
  packed_doubles(out, kTag4Len, positions);
  packed_doubles(out, kTag5Len, rates);
  out.byte(kTag6Len);
  out.byte(kFlagsLength);
  const uint8_t tags[3] = {0x0a, 0x12, 0x1a};
  for (int k = 0; k < 3; ++k) {
    out.byte(tags[k]);
    out.byte(kJoints);
    for (size_t j = 0; j < kJoints; ++j) out.byte(bools[k][j] != 0);
  }
  out.version(w.version);
  return out.bytes();
}

nb::object encode_torque_command(nb::handle value) {
  const Wire& w = registered();
  PyObject* v = value.ptr();
  if (Py_TYPE(v) != reinterpret_cast<PyTypeObject*>(w.torque_command.ptr())) return nb::none();
  Py_ssize_t vehicle_size, mode_size, status_size, reason_size = 0;
  const char* vehicle = name_of(PyTuple_GET_ITEM(v, 0), vehicle_size);
  const char* mode = name_of(PyTuple_GET_ITEM(v, 4), mode_size);
  const char* status = name_of(PyTuple_GET_ITEM(v, 5), status_size);
  PyObject* reason = PyTuple_GET_ITEM(v, 6);
  uint64_t seq;
  double stamp;
  const double* torques = finite_doubles(PyTuple_GET_ITEM(v, 3));
  if (!vehicle || !mode || !status || !seq_of(PyTuple_GET_ITEM(v, 1), seq) ||
      !stamp_of(PyTuple_GET_ITEM(v, 2), w.max_stamp, stamp) || !torques || !PyUnicode_Check(reason))
    return nb::none();
  reason_size = PyUnicode_GET_LENGTH(reason);
  if (reason_size != 0) return nb::none();  // a fallback's reason: protobuf's writer
  int m = 0;
  while (m < kModes && w.mode_name[m].compare(0, std::string::npos, mode, static_cast<size_t>(mode_size)) != 0) ++m;
  int s = 0;
  while (s < kStatuses &&
         w.status_name[s].compare(0, std::string::npos, status, static_cast<size_t>(status_size)) != 0)
    ++s;
  if (m == kModes || s == kStatuses) return nb::none();
  Writer out;
  out.string(kTag1Len, vehicle, static_cast<size_t>(vehicle_size));
  out.byte(kTag2Varint);
  out.varint(seq);
  out.byte(kTag3Double);
  out.raw(&stamp, 8);
  packed_doubles(out, kTag4Len, torques);
  out.string(kTag5Len, mode, static_cast<size_t>(mode_size));
  out.byte(kTag6Varint);
  out.varint(static_cast<uint64_t>(s + 1));
  out.version(w.version);
  return out.bytes();
}

// the (4,) finite float64 array of a per-wheel field, each >= 0; nullptr otherwise
const double* wheel_values(PyObject* o) {
  const double* d = finite_doubles(o, kWheels);
  for (size_t k = 0; d && k < kWheels; ++k)
    if (!(d[k] >= 0.0)) return nullptr;
  return d;
}

// a float (or float subclass) that is finite and >= 0
bool nonnegative_of(PyObject* o, double& value) {
  if (!PyFloat_Check(o)) return false;
  value = PyFloat_AS_DOUBLE(o);
  return std::isfinite(value) && value >= 0.0;
}

// an exact int in int32's range
bool int32_of(PyObject* o, int64_t& value) {
  if (!PyLong_CheckExact(o)) return false;
  int overflow = 0;
  const long long v = PyLong_AsLongLongAndOverflow(o, &overflow);
  if (overflow || (v == -1 && PyErr_Occurred())) {
    PyErr_Clear();
    return false;
  }
  if (v < INT32_MIN || v > INT32_MAX) return false;
  value = v;
  return true;
}

int member_index(const std::string* names, int count, const char* s, Py_ssize_t size) {
  int k = 0;
  while (k < count && names[k].compare(0, std::string::npos, s, static_cast<size_t>(size)) != 0) ++k;
  return k;
}

// a message of three doubles, fields 1..3, each left out at +0.0: a Pose2D (x, y, psi), a
// Twist2D (vx, vy, wz) or the PeriodTimings (compute, latency, frame_interval)
void three_doubles(Writer& out, const uint8_t* tag, size_t tag_size, const double* d) {
  static const uint8_t tags[3] = {0x09, 0x11, 0x19};
  out.raw(tag, tag_size);
  const size_t length_at = out.n;
  out.byte(0);
  for (int k = 0; k < 3; ++k) out.implicit_double(&tags[k], 1, d[k]);
  out.buffer[length_at] = static_cast<uint8_t>(out.n - length_at - 1);  // <= 27
}

nb::object encode_allocator_state(nb::handle value) {
  const Wire& w = registered();
  PyObject* v = value.ptr();
  if (Py_TYPE(v) != reinterpret_cast<PyTypeObject*>(w.allocator_state.ptr()) ||
      PyTuple_GET_SIZE(v) != kStateItems)
    return nb::none();
  PyObject* timings = PyTuple_GET_ITEM(v, 17);
  if (Py_TYPE(timings) != reinterpret_cast<PyTypeObject*>(w.period_timings.ptr()) ||
      PyTuple_GET_SIZE(timings) != 3)
    return nb::none();
  Py_ssize_t vehicle_size, mode_size, solver_size, status_size, reason_size = 0;
  const char* vehicle = name_of(PyTuple_GET_ITEM(v, 0), vehicle_size);
  const char* mode = name_of(PyTuple_GET_ITEM(v, 3), mode_size);
  const char* solver = name_of(PyTuple_GET_ITEM(v, 4), solver_size);
  const char* status = name_of(PyTuple_GET_ITEM(v, 12), status_size);
  if (!vehicle || !mode || !solver || !status) return nb::none();
  const int m = member_index(w.mode_name, kModes, mode, mode_size);
  const int s = member_index(w.status_name, kStatuses, status, status_size);
  if (m == kModes || s == kStatuses) return nb::none();
  uint64_t seq;
  double stamp, solve_time, residual, tracking_error = 0.0, timing[3];
  int64_t iterations;
  if (!seq_of(PyTuple_GET_ITEM(v, 1), seq) || !stamp_of(PyTuple_GET_ITEM(v, 2), w.max_stamp, stamp) ||
      !int32_of(PyTuple_GET_ITEM(v, 14), iterations) || !nonnegative_of(PyTuple_GET_ITEM(v, 15), solve_time) ||
      !nonnegative_of(PyTuple_GET_ITEM(v, 16), residual))
    return nb::none();
  for (int k = 0; k < 3; ++k)
    if (!nonnegative_of(PyTuple_GET_ITEM(timings, k), timing[k])) return nb::none();
  const double* pose = finite_doubles(PyTuple_GET_ITEM(v, 5), 3);
  const double* twist = finite_doubles(PyTuple_GET_ITEM(v, 6), 3);
  const double* slip = finite_doubles(PyTuple_GET_ITEM(v, 7));
  PyArrayObject* subset_array = array_of(PyTuple_GET_ITEM(v, 8), NPY_BOOL);
  const double* pose_error = finite_doubles(PyTuple_GET_ITEM(v, 10), 3);
  PyObject* consensus = PyTuple_GET_ITEM(v, 9);
  if (!pose || !twist || !slip || !subset_array || !pose_error || (consensus != Py_True && consensus != Py_False))
    return nb::none();
  PyObject* tracking = PyTuple_GET_ITEM(v, 11);
  const bool has_tracking = tracking != Py_None;
  if (has_tracking && !nonnegative_of(tracking, tracking_error)) return nb::none();
  PyObject* mu = PyTuple_GET_ITEM(v, 18);
  const double* mu_estimate = nullptr;
  if (mu != Py_None && !(mu_estimate = wheel_values(mu))) return nb::none();
  PyObject* reason_object = PyTuple_GET_ITEM(v, 13);
  if (!PyUnicode_Check(reason_object)) return nb::none();
  const char* reason = PyUnicode_AsUTF8AndSize(reason_object, &reason_size);
  if (!reason) {  // not encodable as UTF-8 (a lone surrogate): protobuf's writer words it
    PyErr_Clear();
    return nb::none();
  }
  if (reason_size > kMaxReason) return nb::none();

  // tags: fields 1..15 one byte, 16..19 two (field 16 = 0x81 0x01: (16 << 3 | 1) as a varint)
  static const uint8_t kPose = 0x32, kTwist = 0x3a, kPoseError = 0x5a, kSolveTime[2] = {0x81, 0x01},
                       kResidual[2] = {0x89, 0x01}, kTimings[2] = {0x92, 0x01}, kMu[2] = {0x9a, 0x01};
  Writer out;
  out.string(kTag1Len, vehicle, static_cast<size_t>(vehicle_size));  // 1 vehicle
  out.byte(kTag2Varint);  // 2 frame_seq (optional)
  out.varint(seq);
  out.byte(kTag3Double);  // 3 frame_stamp (optional)
  out.raw(&stamp, 8);
  out.string(kTag4Len, mode, static_cast<size_t>(mode_size));  // 4 mode
  out.string(kTag5Len, solver, static_cast<size_t>(solver_size));  // 5 solver
  three_doubles(out, &kPose, 1, pose);  // 6 estimated_pose_in_world
  three_doubles(out, &kTwist, 1, twist);  // 7 estimated_twist_in_body
  packed_doubles(out, 0x42, slip);  // 8 slip, packed
  const auto* subset = static_cast<const uint8_t*>(PyArray_DATA(subset_array));
  out.byte(0x4a);  // 9 subset, packed
  out.byte(kJoints);
  for (size_t j = 0; j < kJoints; ++j) out.byte(subset[j] != 0);
  if (consensus == Py_True) {  // 10 consensus, left out when false
    out.byte(0x50);
    out.byte(1);
  }
  three_doubles(out, &kPoseError, 1, pose_error);  // 11 pose_error_in_world
  if (has_tracking) {  // 12 tracking_error (optional): 0.0 written too
    out.byte(0x61);
    out.raw(&tracking_error, 8);
  }
  out.byte(0x68);  // 13 status
  out.varint(static_cast<uint64_t>(s + 1));
  if (reason_size > 0) {  // 14 fallback_reason
    out.byte(0x72);
    out.varint(static_cast<uint64_t>(reason_size));
    out.raw(reason, static_cast<size_t>(reason_size));
  }
  if (iterations != 0) {  // 15 iterations, an int32: a negative one sign-extended, 10 bytes
    out.byte(0x78);
    out.varint(static_cast<uint64_t>(iterations));
  }
  out.implicit_double(kSolveTime, 2, solve_time);  // 16 solve_time
  out.implicit_double(kResidual, 2, residual);  // 17 residual
  three_doubles(out, kTimings, 2, timing);  // 18 timings
  if (mu_estimate) {  // 19 mu_estimate, packed, when not None
    out.raw(kMu, 2);
    out.byte(kWheels * sizeof(double));
    out.raw(mu_estimate, kWheels * sizeof(double));
  }
  out.version(w.version);
  return out.bytes();
}

std::string text_of(nb::handle o, const char* what) {
  if (!PyUnicode_Check(o.ptr())) throw nb::type_error((std::string(what) + ": must be str members").c_str());
  return nb::cast<std::string>(nb::str(o));
}

}  // namespace

void bind_wire(nb::module_& m) {
  if (_import_array() < 0) throw nb::python_error();

  m.def(
      "register_wire",
      [](nb::handle encoder_frame, nb::handle driver_flags, nb::handle torque_command, nb::handle allocator_state,
         nb::handle period_timings, nb::tuple modes, nb::tuple statuses, uint64_t version, double max_stamp) {
        if (nb::len(modes) != kModes) throw nb::value_error("modes: must have 4 members");
        if (nb::len(statuses) != kStatuses) throw nb::value_error("statuses: must have 6 members");
        for (nb::handle t : {encoder_frame, driver_flags, torque_command, allocator_state, period_timings})
          if (!PyType_Check(t.ptr()) || !PyType_IsSubtype(reinterpret_cast<PyTypeObject*>(t.ptr()), &PyTuple_Type))
            throw nb::type_error("register_wire: the value types must be named tuple classes");
        auto* w = wire ? wire : new Wire();
        w->encoder_frame = nb::borrow(encoder_frame);
        w->driver_flags = nb::borrow(driver_flags);
        w->torque_command = nb::borrow(torque_command);
        w->allocator_state = nb::borrow(allocator_state);
        w->period_timings = nb::borrow(period_timings);
        for (int k = 0; k < kModes; ++k) {
          w->mode[k] = nb::borrow(modes[k]);
          w->mode_name[k] = text_of(modes[k], "modes");
        }
        for (int k = 0; k < kStatuses; ++k) {
          w->status[k] = nb::borrow(statuses[k]);
          w->status_name[k] = text_of(statuses[k], "statuses");
        }
        w->version = version;
        w->max_stamp = max_stamp;
        wire = w;
      },
      "encoder_frame"_a, "driver_flags"_a, "torque_command"_a, "allocator_state"_a, "period_timings"_a, "modes"_a,
      "statuses"_a, "version"_a, "max_stamp"_a,
      "The value classes the wire fast path reads and writes (EncoderFrame, DriverFlags, TorqueCommand, "
      "AllocatorState, PeriodTimings), "
      "the ControllerMode members, the AllocationStatus members by proto number (1..6), the schema "
      "version and MAX_STAMP [s].");
  m.def("decode_encoder_frame", &decode_encoder_frame, "payload"_a.none(),
        "The EncoderFrame of a canonical valid payload (bytes); None for any other (protobuf's reader "
        "then decides).");
  m.def("decode_torque_command", &decode_torque_command, "payload"_a.none(),
        "The TorqueCommand of a canonical valid payload without a fallback reason; None for any "
        "other.");
  m.def("encode_encoder_frame", &encode_encoder_frame, "value"_a.none(),
        "The payload of a valid EncoderFrame of numpy float64 / bool (8,) arrays, byte for byte "
        "protobuf's; None for any other value.");
  m.def("encode_torque_command", &encode_torque_command, "value"_a.none(),
        "The payload of a valid TorqueCommand (float64 (8,) torques, no fallback reason), byte for "
        "byte protobuf's; None for any other value.");
  m.def("encode_allocator_state", &encode_allocator_state, "value"_a.none(),
        "The payload of a valid AllocatorState (float64 (3,) pose, twist and pose error, (8,) slip, bool "
        "(8,) subset, a bool consensus, (4,) mu estimate or None, a fallback reason of at most 256 UTF-8 "
        "bytes), byte for byte protobuf's; None for any other value.");
}
