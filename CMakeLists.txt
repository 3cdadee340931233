# The compiled control core: allocator._core (C++17, nanobind), built by scikit-build-core.
# The numpy implementation in allocator/ is the reference and the test oracle.
cmake_minimum_required(VERSION 3.18...3.31)
project(pcv_core LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)
# nanobind comes from the build requirements (pip installs it into the build
# environment); ask that interpreter where its CMake package is. No network fetch.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)

nanobind_add_module(_core NB_STATIC NOMINSIZE
  src/core/module.cpp
  src/core/estimator.cpp
  src/core/dynamics.cpp
  src/core/allocation.cpp
  src/core/period.cpp
  src/core/qp_daqp.cpp
  src/core/period_bindings.cpp)
target_include_directories(_core PRIVATE src/core)
# Results must match numpy to round-off: -O3 (Release) without any fast-math, and no
# contraction of a*b+c into FMA (which -march=... would otherwise allow).
target_compile_options(_core PRIVATE -O3 -fno-fast-math -ffp-contract=off -Wall -Wextra)


# -- the fused period: daqp's C library and numpy's C API (h-kernel) ------------------------
# The compiled period solves its QP with daqp's C API (src/core/qp_daqp.cpp). daqp's C
# sources come from its published source package on PyPI, at the version of the daqp Python
# package (pyproject.toml pins both to PCV_DAQP_VERSION): pip fetches the sdist through its
# configured index into the build directory, its SHA256 is checked against the one pinned
# here, and the C files are compiled into a static library of this extension. Nothing of
# daqp is in this repository. daqp is MIT-licensed (Copyright (c) 2022 Daniel Arnström; the
# LICENSE file is in the sdist). Offline: -DPCV_DAQP_SDIST=/path/to/daqp-0.11.0.tar.gz
# (checked against the same SHA256).
set(PCV_DAQP_VERSION 0.11.0)
set(PCV_DAQP_SHA256 2f27baf18d2acca14186498e651b34e0bed455627e777d3fd8ba655e7e40f920)
set(PCV_DAQP_DIR "${CMAKE_BINARY_DIR}/_daqp")
set(PCV_DAQP_SDIST "" CACHE FILEPATH "daqp-${PCV_DAQP_VERSION}.tar.gz (empty: pip download)")
set(_daqp_archive "${PCV_DAQP_DIR}/daqp-${PCV_DAQP_VERSION}.tar.gz")
if(PCV_DAQP_SDIST)
  set(_daqp_archive "${PCV_DAQP_SDIST}")
elseif(NOT EXISTS "${_daqp_archive}")
  message(STATUS "daqp ${PCV_DAQP_VERSION}: pip download of the source package")
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -m pip download "daqp==${PCV_DAQP_VERSION}" --no-binary daqp
            --no-deps --disable-pip-version-check -d "${PCV_DAQP_DIR}"
    RESULT_VARIABLE _daqp_download OUTPUT_VARIABLE _daqp_log ERROR_VARIABLE _daqp_log)
  if(NOT _daqp_download EQUAL 0 OR NOT EXISTS "${_daqp_archive}")
    message(FATAL_ERROR "daqp ${PCV_DAQP_VERSION}: `pip download daqp==${PCV_DAQP_VERSION} "
                        "--no-binary daqp` failed (or pass -DPCV_DAQP_SDIST=...):\n${_daqp_log}")
  endif()
endif()
file(SHA256 "${_daqp_archive}" _daqp_sha256)
if(NOT _daqp_sha256 STREQUAL PCV_DAQP_SHA256)
  message(FATAL_ERROR "daqp ${PCV_DAQP_VERSION}: ${_daqp_archive} has SHA256 ${_daqp_sha256}, "
                      "expected ${PCV_DAQP_SHA256}")
endif()
set(_daqp_src "${PCV_DAQP_DIR}/daqp-${PCV_DAQP_VERSION}/csrc")
if(NOT EXISTS "${_daqp_src}/src/api.c")
  file(ARCHIVE_EXTRACT INPUT "${_daqp_archive}" DESTINATION "${PCV_DAQP_DIR}")
endif()
add_library(pcv_daqp STATIC
  ${_daqp_src}/src/api.c ${_daqp_src}/src/avi.c ${_daqp_src}/src/auxiliary.c
  ${_daqp_src}/src/bnb.c ${_daqp_src}/src/daqp.c ${_daqp_src}/src/daqp_prox.c
  ${_daqp_src}/src/eq_elim.c ${_daqp_src}/src/factorization.c ${_daqp_src}/src/hierarchical.c
  ${_daqp_src}/src/presolve.c ${_daqp_src}/src/utils.c)
target_include_directories(pcv_daqp PUBLIC "${_daqp_src}/include")
set_target_properties(pcv_daqp PROPERTIES POSITION_INDEPENDENT_CODE ON C_VISIBILITY_PRESET hidden)
# the flags of daqp's own Python extension (its setup.py), so that both solve alike
target_compile_options(pcv_daqp PRIVATE -O3 -DPROFILING -fassociative-math -fno-signed-zeros
                                        -fno-trapping-math -w)
find_library(PCV_LIBM m)
if(PCV_LIBM)
  target_link_libraries(pcv_daqp PRIVATE ${PCV_LIBM})
endif()
target_link_libraries(_core PRIVATE pcv_daqp)
# numpy's C API: the fused step reads its input arrays and creates its result arrays
# directly (numpy is a build requirement, pyproject.toml)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import numpy; print(numpy.get_include())"
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE PCV_NUMPY_INCLUDE RESULT_VARIABLE _numpy_found)
if(NOT _numpy_found EQUAL 0)
  message(FATAL_ERROR "numpy (a build requirement) is not importable by ${Python_EXECUTABLE}")
endif()
target_include_directories(_core PRIVATE "${PCV_NUMPY_INCLUDE}")
# -- end of the fused period's block --------------------------------------------------------

install(TARGETS _core LIBRARY DESTINATION allocator)
# the bundled configs (allocator/bundled_configs.py): the repository's configs/ as allocator/configs
install(DIRECTORY configs/ DESTINATION allocator/configs)

# The plant's compiled backend: sim._plant (C++17, nanobind, src/plant/), bit-identical
# to the Python reference in sim/: no fast-math, no FMA contraction, and sin/cos not
# treated as builtins (GCC would otherwise fuse them into one sincos call).
nanobind_add_module(_plant NB_STATIC NOMINSIZE src/plant/module.cpp)
target_include_directories(_plant PRIVATE src/plant)
target_compile_options(_plant PRIVATE -O2 -fno-fast-math -ffp-contract=off
  -fno-builtin-sin -fno-builtin-cos -fno-builtin-sincos -Wall -Wextra)
install(TARGETS _plant LIBRARY DESTINATION sim)
