cmake_minimum_required(VERSION 3.18)
project(rheompm LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
option(RHEOMPM_NATIVE "Optimise for the building machine's CPU (-march=native)" ON)

find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)
find_package(OpenMP)

file(GLOB RHEOMPM_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/cpp/src/*.cpp")
nanobind_add_module(_core NB_STATIC ${RHEOMPM_SOURCES})
target_include_directories(_core PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/cpp/include")
if(OpenMP_CXX_FOUND)
  target_link_libraries(_core PRIVATE OpenMP::OpenMP_CXX)
else()
  message(WARNING "OpenMP not found: the core will run on one thread")
endif()
if(NOT MSVC)
  # errno from sqrt/exp is never read; without it the compiler can inline and vectorise them.
  target_compile_options(_core PRIVATE -O3 -fno-math-errno -Wall -Wextra)
  if(RHEOMPM_NATIVE)
    include(CheckCXXCompilerFlag)
    check_cxx_compiler_flag(-march=native HAS_MARCH_NATIVE)
    if(HAS_MARCH_NATIVE)
      target_compile_options(_core PRIVATE -march=native)
    endif()
  endif()
endif()
install(TARGETS _core LIBRARY DESTINATION rheompm)
# The paper's scenes travel with the package, so `rheompm run cube_impact_1` and the studies work
# from an installed copy too (rheompm/scene/library.py), with the meshes they read.
install(DIRECTORY scenes/ DESTINATION rheompm/scenes FILES_MATCHING PATTERN "*.toml" PATTERN "*.obj" PATTERN "*.gcode")
