# The compiled control core: allocator._core (C++17, nanobind), built by scikit-build-core.
# The numpy implementation in allocator/ is the reference and the test oracle.
cmake_minimum_required(VERSION 3.18...3.31)
project(pcv_core LANGUAGES CXX)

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
  src/core/allocation.cpp)
target_include_directories(_core PRIVATE src/core)
# Results must match numpy to round-off: -O3 (Release) without any fast-math, and no
# contraction of a*b+c into FMA (which -march=... would otherwise allow).
target_compile_options(_core PRIVATE -O3 -fno-fast-math -ffp-contract=off -Wall -Wextra)

install(TARGETS _core LIBRARY DESTINATION allocator)

# The plant's compiled backend: sim._plant (C++17, nanobind, src/plant/), bit-identical
# to the Python reference in sim/: no fast-math, no FMA contraction, and sin/cos not
# treated as builtins (GCC would otherwise fuse them into one sincos call).
nanobind_add_module(_plant NB_STATIC NOMINSIZE src/plant/module.cpp)
target_include_directories(_plant PRIVATE src/plant)
target_compile_options(_plant PRIVATE -O2 -fno-fast-math -ffp-contract=off
  -fno-builtin-sin -fno-builtin-cos -fno-builtin-sincos -Wall -Wextra)
install(TARGETS _plant LIBRARY DESTINATION sim)
