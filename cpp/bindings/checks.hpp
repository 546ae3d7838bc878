// Argument checking shared by every binding: dtype float64, C-contiguous, shape, finiteness.
// A violation raises ValueError naming the argument and the expected shape; nothing crashes the interpreter.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cmath>
#include <initializer_list>
#include <sstream>
#include <string>
#include <vector>

#include "dsr/arm_kinematics.hpp"

namespace dsr::bindings {

namespace py = pybind11;

/// Marks the leading batch dimension of an expected shape.
constexpr py::ssize_t kBatch = -1;

inline std::string shape_string(const std::vector<py::ssize_t>& shape) {
  std::ostringstream s;
  s << "(";
  for (size_t i = 0; i < shape.size(); ++i) {
    if (i) s << ", ";
    if (shape[i] == kBatch) s << "N"; else s << shape[i];
  }
  if (shape.size() == 1) s << ",";
  s << ")";
  return s.str();
}

inline std::string actual_shape(const py::array& a) {
  std::vector<py::ssize_t> shape(a.shape(), a.shape() + a.ndim());
  return shape_string(shape);
}

/// Checks shape and layout against an expected shape, where kBatch entries must equal n (n < 0: take it from here).
inline void check_shape_and_layout(const py::array& a, const char* name, const std::vector<py::ssize_t>& expected,
                                   py::ssize_t& n) {
  bool ok = a.ndim() == static_cast<py::ssize_t>(expected.size());
  for (size_t i = 0; ok && i < expected.size(); ++i) {
    if (expected[i] == kBatch) {
      if (n < 0) n = a.shape(i);
      ok = a.shape(i) == n;
    } else {
      ok = a.shape(i) == expected[i];
    }
  }
  if (!ok) {
    std::string msg = std::string(name) + ": expected shape " + shape_string(expected);
    if (n >= 0) msg += " with N = " + std::to_string(n);
    throw py::value_error(msg + ", got " + actual_shape(a));
  }
  if (!(a.flags() & py::array::c_style)) {
    throw py::value_error(std::string(name) + ": expected a C-contiguous (row-major) array of shape " +
                          shape_string(expected) + "; use numpy.ascontiguousarray");
  }
}

/// Checks a float64 array's dtype, shape and layout.
inline void check_array(const py::array& a, const char* name, const std::vector<py::ssize_t>& expected,
                        py::ssize_t& n) {
  if (!py::isinstance<py::array_t<double>>(a) || a.dtype().kind() != 'f' || a.itemsize() != 8) {
    throw py::value_error(std::string(name) + ": expected a float64 array of shape " + shape_string(expected) +
                          ", got dtype " + std::string(py::str(a.dtype())));
  }
  check_shape_and_layout(a, name, expected, n);
}

/// A read-only float64 input; rejects NaN and infinity unless allow_nonfinite.
inline const double* input(const py::array& a, const char* name, std::vector<py::ssize_t> expected, py::ssize_t& n,
                           bool allow_nonfinite = false) {
  check_array(a, name, expected, n);
  const double* p = static_cast<const double*>(a.data());
  if (!allow_nonfinite) {
    const py::ssize_t size = a.size();
    for (py::ssize_t i = 0; i < size; ++i) {
      if (!std::isfinite(p[i])) {
        throw py::value_error(std::string(name) + ": contains a non-finite value (NaN or inf) at flat index " +
                              std::to_string(i));
      }
    }
  }
  return p;
}

/// A writable float64 output of exactly the expected shape.
inline double* output(py::array& a, const char* name, std::vector<py::ssize_t> expected, py::ssize_t& n) {
  check_array(a, name, expected, n);
  if (!a.writeable()) throw py::value_error(std::string(name) + ": output array is read-only");
  return static_cast<double*>(a.mutable_data());
}

/// A writable output of another dtype T (for example int32 iteration counts or uint8 flags).
template <typename T>
inline T* output_as(py::array& a, const char* name, std::vector<py::ssize_t> expected, py::ssize_t& n) {
  if (!py::isinstance<py::array_t<T>>(a) || !a.dtype().is(py::dtype::of<T>())) {
    throw py::value_error(std::string(name) + ": expected an array of dtype " +
                          std::string(py::str(py::dtype::of<T>())) + " and shape " + shape_string(expected) +
                          ", got dtype " + std::string(py::str(a.dtype())));
  }
  check_shape_and_layout(a, name, expected, n);
  if (!a.writeable()) throw py::value_error(std::string(name) + ": output array is read-only");
  return static_cast<T*>(a.mutable_data());
}

/// Rejects quaternions (count rows of 4) too close to zero to normalize: they name no orientation.
/// The kernels normalize every other quaternion themselves.
inline void check_nonzero_quaternions(const double* q, py::ssize_t count, const char* name) {
  for (py::ssize_t i = 0; i < count; ++i) {
    const double norm2 = q[4 * i] * q[4 * i] + q[4 * i + 1] * q[4 * i + 1] + q[4 * i + 2] * q[4 * i + 2] +
                         q[4 * i + 3] * q[4 * i + 3];
    if (!(norm2 > 1e-18)) {
      throw py::value_error(std::string(name) + ": zero-norm quaternion at row " + std::to_string(i));
    }
  }
}

/// Raises ValueError for IK settings the solver cannot run with (negative counts, damping, tolerances).
inline void check_ik_settings(const ArmIkSettings& settings) {
  if (settings.max_iterations < 0) throw py::value_error("settings.max_iterations: must be >= 0");
  if (!(settings.damping >= 0.0) || !(settings.error_damping >= 0.0) || !(settings.max_step > 0.0) ||
      !(settings.tol_position > 0.0) || !(settings.tol_rotation > 0.0)) {
    throw py::value_error("settings: damping, error_damping must be >= 0; max_step, tolerances > 0");
  }
  if (settings.damping == 0.0 && settings.error_damping == 0.0) {
    throw py::value_error("settings: damping and error_damping cannot both be 0 (singular systems)");
  }
}

/// Outputs must not overlap inputs (kernels read inputs while writing outputs).
inline void check_no_alias(const py::array& in, const char* in_name, const py::array& out, const char* out_name) {
  const char* a0 = static_cast<const char*>(in.data());
  const char* a1 = a0 + in.nbytes();
  const char* b0 = static_cast<const char*>(out.data());
  const char* b1 = b0 + out.nbytes();
  if (a0 < b1 && b0 < a1) {
    throw py::value_error(std::string(out_name) + ": output must not share memory with input " + in_name);
  }
}

}  // namespace dsr::bindings
