cmake_minimum_required(VERSION 3.18)
project(tandem_core LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(TANDEM_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)

find_package(Python 3.11 COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)
find_package(Threads REQUIRED)

# The engine proper: everything but the bindings, so native tests and tools can link it.
add_library(tandem_engine STATIC
  src/accel/bvh_build.cpp
  src/accel/kd_build.cpp
  src/scene/scene.cpp
  src/scene/trace_isa.cpp
  src/render/dispatch.cpp
  src/render/emitters.cpp
  src/render/ggx_albedo.cpp
  src/render/integrator.cpp
  src/render/render_plan.cpp
  src/render/shading.cpp
  src/render/tile_renderer.cpp)
target_include_directories(tandem_engine PUBLIC src)
target_link_libraries(tandem_engine PUBLIC Threads::Threads)

if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(tandem_engine PRIVATE -Wall -Wextra -Wpedantic -Wshadow)
  # Strict IEEE semantics: the watertight and robust tests rely on exact float behaviour,
  # so no -ffast-math. x86-64-v2 (SSE4.2) is the portable baseline; wider ISAs come
  # through runtime dispatch.
  if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
    target_compile_options(tandem_engine PUBLIC -march=x86-64-v2)
  endif()
  # No fused multiply-add contraction: the watertight test needs a*b - c*d rounded the
  # same way for both triangles of a shared edge, and packet lanes must compute exactly
  # what the scalar kernel computes.
  target_compile_options(tandem_engine PUBLIC -fno-math-errno -ffp-contract=off)
endif()

# The trace kernels, compiled once per ISA from one source (src/scene/trace_kernels.cpp):
# the x86-64-v2 baseline (SSE4.2) always, AVX2 (x86-64-v3) and AVX-512 (x86-64-v4) on
# x86-64 with GCC or Clang; src/scene/trace_isa.cpp picks one at run time. Elsewhere
# (e.g. arm64) one portable copy ("generic": the SIMD wrapper's scalar fallback).
if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64" AND CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  set(TANDEM_KERNEL_ISAS sse42 avx2 avx512)
elseif(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  set(TANDEM_KERNEL_ISAS sse42)
else()
  set(TANDEM_KERNEL_ISAS generic)
endif()
foreach(isa IN LISTS TANDEM_KERNEL_ISAS)
  string(TOUPPER "${isa}" ISA)
  add_library(tandem_kernels_${isa} OBJECT src/scene/trace_kernels.cpp)
  target_include_directories(tandem_kernels_${isa} PRIVATE src)
  target_compile_definitions(tandem_kernels_${isa} PRIVATE TANDEM_ISA=${isa} TANDEM_ISA_${ISA}=1)
  target_link_libraries(tandem_kernels_${isa} PRIVATE Threads::Threads)
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(tandem_kernels_${isa} PRIVATE -Wall -Wextra -Wpedantic -Wshadow)
  endif()
  # The same flags as the engine (baseline -march, no FP contraction, sanitizers):
  # kernels of every ISA compute bit for bit the same answers.
  target_compile_options(tandem_kernels_${isa} PRIVATE $<TARGET_PROPERTY:tandem_engine,INTERFACE_COMPILE_OPTIONS>)
  target_sources(tandem_engine PRIVATE $<TARGET_OBJECTS:tandem_kernels_${isa}>)
  target_compile_definitions(tandem_engine PRIVATE TANDEM_HAVE_ISA_${ISA}=1)
endforeach()

if(TANDEM_SANITIZE)
  target_compile_options(tandem_engine PUBLIC -fsanitize=address,undefined -fno-omit-frame-pointer)
  target_link_options(tandem_engine PUBLIC -fsanitize=address,undefined)
endif()

nanobind_add_module(tandem_core NB_STATIC src/bindings/module.cpp src/bindings/arrays.cpp)
target_link_libraries(tandem_core PRIVATE tandem_engine)
install(TARGETS tandem_core LIBRARY DESTINATION .)
