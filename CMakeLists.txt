cmake_minimum_required(VERSION 3.20)
project(dsr_core VERSION 0.1.0 LANGUAGES CXX)

# When built by scikit-build-core (pip install .) the Python module is on and the gtest suite is off.
if(DEFINED SKBUILD)
  set(_dsr_python_default ON)
  set(_dsr_tests_default OFF)
else()
  set(_dsr_python_default OFF)
  set(_dsr_tests_default ON)
endif()
option(DSR_BUILD_PYTHON "Build the pybind11 module dsr._core" ${_dsr_python_default})
option(DSR_BUILD_TESTS "Build the GoogleTest suite (needs Debian's libgtest-dev)" ${_dsr_tests_default})
option(DSR_NATIVE "Compile for this machine's CPU (-march=native); off for portable wheels" OFF)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# Eigen: the system's when present, else the one from the PyPI package cmeel-eigen.
find_package(Eigen3 3.3 QUIET NO_MODULE)
if(NOT Eigen3_FOUND)
  find_package(Python COMPONENTS Interpreter REQUIRED)
  execute_process(COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
                  OUTPUT_VARIABLE _cmeel_prefix OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _cmeel_rc)
  if(NOT _cmeel_rc EQUAL 0)
    message(FATAL_ERROR "Eigen3 not found: install Debian's libeigen3-dev or the PyPI package cmeel-eigen")
  endif()
  list(APPEND CMAKE_PREFIX_PATH "${_cmeel_prefix}")
  find_package(Eigen3 3.3 REQUIRED NO_MODULE)
endif()
message(STATUS "dsr: Eigen ${Eigen3_VERSION} from ${Eigen3_DIR}")

# The robot description, compiled in from the project's single source file.
include(cmake/DsrDescription.cmake)
set(DSR_DESCRIPTION_JSON "${PROJECT_SOURCE_DIR}/python/dsr/robot/panda_allegro.json")
set(DSR_GENERATED_DIR "${PROJECT_BINARY_DIR}/generated")
dsr_generate_description("${DSR_DESCRIPTION_JSON}" "${DSR_GENERATED_DIR}/dsr/default_description.hpp")

file(GLOB DSR_CORE_SOURCES CONFIGURE_DEPENDS "${PROJECT_SOURCE_DIR}/cpp/src/*.cpp")
add_library(dsr_core STATIC ${DSR_CORE_SOURCES})
target_include_directories(dsr_core PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/cpp/include>
  $<BUILD_INTERFACE:${DSR_GENERATED_DIR}>)
# std::thread (the batched kernels' pool, dsr/thread_pool.hpp) needs the platform's thread library.
find_package(Threads REQUIRED)
target_link_libraries(dsr_core PUBLIC Eigen3::Eigen Threads::Threads)
target_compile_options(dsr_core PRIVATE $<$<CXX_COMPILER_ID:GNU,Clang>:-Wall -Wextra -Wpedantic>)
if(DSR_NATIVE)
  target_compile_options(dsr_core PUBLIC -march=native)
endif()

if(DSR_BUILD_PYTHON)
  find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
  find_package(pybind11 CONFIG REQUIRED)
  file(GLOB DSR_BINDING_SOURCES CONFIGURE_DEPENDS "${PROJECT_SOURCE_DIR}/cpp/bindings/*.cpp")
  pybind11_add_module(_core ${DSR_BINDING_SOURCES})
  target_link_libraries(_core PRIVATE dsr_core)
  install(TARGETS _core LIBRARY DESTINATION dsr)
  # The YAML configs ship inside the package (dsr.paths.config_dir finds them there or in a checkout), with the
  # meshes a task's YAML names (configs/tasks/meshes/: the example mug's).
  install(DIRECTORY "${PROJECT_SOURCE_DIR}/configs/" DESTINATION dsr/configs
          FILES_MATCHING PATTERN "*.yaml" PATTERN "*.obj" PATTERN "*.stl")
  # The shipped checkpoints and their manifest (dsr.assets), installed explicitly so that they ship even where a
  # .gitignore pattern (e.g. *.pt for run folders) would drop them from the wheel's copy of python/dsr.
  install(DIRECTORY "${PROJECT_SOURCE_DIR}/python/dsr/assets/" DESTINATION dsr/assets
          FILES_MATCHING PATTERN "manifest.json" PATTERN "*.pt")
endif()

if(DSR_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  file(GLOB DSR_TEST_SOURCES CONFIGURE_DEPENDS "${PROJECT_SOURCE_DIR}/cpp/tests/*.cpp")
  add_executable(dsr_core_tests ${DSR_TEST_SOURCES})
  target_link_libraries(dsr_core_tests PRIVATE dsr_core GTest::gtest GTest::gtest_main)
  include(GoogleTest)
  gtest_discover_tests(dsr_core_tests DISCOVERY_TIMEOUT 60)
endif()
