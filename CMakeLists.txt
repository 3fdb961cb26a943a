cmake_minimum_required(VERSION 3.18)
project(nerfc C)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_C_FLAGS_RELEASE "-O3 -DNDEBUG")

find_package(OpenMP REQUIRED)
find_package(PkgConfig REQUIRED)
find_package(ZLIB REQUIRED)
find_package(PNG REQUIRED)
find_package(JPEG REQUIRED)
pkg_check_modules(CJSON REQUIRED libcjson)
# OpenBLAS is optional and never linked into nerfc: bench_gemm compares the project's SGEMM with
# it when it is installed (sh scripts/install-deps.sh bench); -DNRF_BENCH_OPENBLAS=OFF builds as
# if it were absent.
option(NRF_BENCH_OPENBLAS "compare bench_gemm against OpenBLAS when it is installed" ON)
if(NRF_BENCH_OPENBLAS)
  find_library(OPENBLAS_LIB NAMES openblas)
  find_path(OPENBLAS_INC cblas.h PATHS /usr/include/x86_64-linux-gnu/openblas-pthread
    /usr/include/openblas /usr/include)
endif()

# Baseline ISA is plain x86-64; SIMD kernels opt in per function with target attributes
# and are chosen at run time (core/cpu.c), so the binary runs on machines without AVX-512.
add_compile_options(-Wall -Wextra -Werror -D_GNU_SOURCE -fno-math-errno)

# The viewer's HTTP + WebSocket server (Debian's libcivetweb-dev ships no pkg-config file).
find_path(CIVETWEB_INCLUDE_DIR civetweb.h)
find_library(CIVETWEB_LIB civetweb)
if(NOT CIVETWEB_INCLUDE_DIR OR NOT CIVETWEB_LIB)
  message(FATAL_ERROR "civetweb not found (the viewer's server): sh scripts/install-deps.sh "
    "installs libcivetweb-dev")
endif()
find_package(Threads REQUIRED)

# Mesh simplification (export mesh --faces): Debian's libmeshoptimizer-dev (its CMake package).
find_package(meshoptimizer QUIET CONFIG)
if(NOT meshoptimizer_FOUND)
  message(FATAL_ERROR "meshoptimizer not found (export mesh's simplifier): sh scripts/install-deps.sh "
    "installs libmeshoptimizer-dev")
endif()

# MPI (Debian's OpenMPI: libopenmpi-dev, openmpi-bin) for training, rendering and evaluation over
# several processes (src/core/dist.c). AUTO: compiled in when found; OFF: never; ON: required.
set(NRF_MPI AUTO CACHE STRING "MPI support: ON, OFF or AUTO")
set_property(CACHE NRF_MPI PROPERTY STRINGS ON OFF AUTO)
if(NOT NRF_MPI STREQUAL "OFF")
  if(NRF_MPI STREQUAL "ON")
    find_package(MPI REQUIRED COMPONENTS C)
  else()
    find_package(MPI QUIET COMPONENTS C)
  endif()
endif()
if(MPI_C_FOUND)
  message(STATUS "MPI: ${MPI_C_LIBRARIES} (mpirun: ${MPIEXEC_EXECUTABLE})")
else()
  message(STATUS "MPI: not compiled in")
endif()

# The viewer's page (src/view/assets/) is embedded in the binary at build time.
file(GLOB NRF_VIEW_ASSETS CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/view/assets/*)
add_custom_command(OUTPUT ${CMAKE_BINARY_DIR}/view_assets.c
  COMMAND ${CMAKE_COMMAND} -DDIR=${CMAKE_SOURCE_DIR}/src/view/assets
    -DOUT=${CMAKE_BINARY_DIR}/view_assets.c -P ${CMAKE_SOURCE_DIR}/scripts/embed_assets.cmake
  DEPENDS ${NRF_VIEW_ASSETS} ${CMAKE_SOURCE_DIR}/scripts/embed_assets.cmake
  COMMENT "Embedding the viewer's page assets" VERBATIM)

file(GLOB NRF_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/*/*.c)
list(FILTER NRF_SOURCES EXCLUDE REGEX ".*/src/cli/.*")
add_library(nrf STATIC ${NRF_SOURCES} ${CMAKE_BINARY_DIR}/view_assets.c)
target_include_directories(nrf PUBLIC ${CMAKE_SOURCE_DIR}/src ${CJSON_INCLUDE_DIRS})
target_include_directories(nrf PRIVATE ${CIVETWEB_INCLUDE_DIR})
target_link_libraries(nrf PUBLIC OpenMP::OpenMP_C ZLIB::ZLIB PNG::PNG JPEG::JPEG ${CJSON_LIBRARIES}
  ${CIVETWEB_LIB} Threads::Threads meshoptimizer::meshoptimizer m)
if(MPI_C_FOUND)
  target_compile_definitions(nrf PUBLIC NRF_HAVE_MPI)
  target_link_libraries(nrf PUBLIC MPI::MPI_C)
endif()

file(GLOB NRF_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/cli/*.c)
# the commands, compiled once: nerfc and (tests, MPI builds) nerfc_nompi link the same objects
add_library(nrf_cli OBJECT ${NRF_CLI_SOURCES})
target_link_libraries(nrf_cli PUBLIC nrf)
add_executable(nerfc $<TARGET_OBJECTS:nrf_cli>)
target_link_libraries(nerfc PRIVATE nrf)
set_target_properties(nerfc PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

file(GLOB NRF_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/bench/*.c)
foreach(src ${NRF_BENCH_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE nrf)
endforeach()
if(OPENBLAS_LIB AND OPENBLAS_INC)
  message(STATUS "bench_gemm compares against OpenBLAS (${OPENBLAS_LIB})")
  target_compile_definitions(bench_gemm PRIVATE NRF_HAVE_OPENBLAS)
  target_include_directories(bench_gemm PRIVATE ${OPENBLAS_INC})
  target_link_libraries(bench_gemm PRIVATE ${OPENBLAS_LIB})
else()
  message(STATUS "OpenBLAS not found: bench_gemm times the project's SGEMM only")
endif()

include(CTest)
if(BUILD_TESTING)
  find_library(CMOCKA_LIB cmocka REQUIRED)
  file(GLOB NRF_TESTS CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/test_*.c)
  # OMP_WAIT_POLICY=passive: OpenMP threads that spin at barriers slow a machine shared with other
  # jobs several times over (the lego training of test_mesh: 160 s spinning, 44 s passive, both
  # under a load of about 7 on two cores).
  foreach(src ${NRF_TESTS})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE nrf ${CMOCKA_LIB})
    add_test(NAME ${name} COMMAND ${name})
    set_tests_properties(${name} PROPERTIES ENVIRONMENT
      "NRF_SHARED_DATA=${CMAKE_SOURCE_DIR}/../shared/data;NRF_SOURCE_DIR=${CMAKE_SOURCE_DIR};NRF_NERFC=$<TARGET_FILE:nerfc>;OMP_WAIT_POLICY=passive")
  endforeach()
  add_executable(golden_dump ${CMAKE_SOURCE_DIR}/tests/tools/golden_dump.c)
  target_link_libraries(golden_dump PRIVATE nrf)
  add_executable(model_diff ${CMAKE_SOURCE_DIR}/tests/tools/model_diff.c)
  target_link_libraries(model_diff PRIVATE nrf)
  # Debian's interpreter (with python3-numpy), not whatever python3 is first on PATH.
  find_program(NRF_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
  if(NOT NRF_PYTHON)
    find_program(NRF_PYTHON NAMES python3 REQUIRED)
  endif()
  add_test(NAME test_golden COMMAND ${NRF_PYTHON} ${CMAKE_SOURCE_DIR}/tests/test_golden.py
    $<TARGET_FILE:golden_dump>)
  set_tests_properties(test_golden PROPERTIES SKIP_RETURN_CODE 77)
  # The HTML report in headless Chromium (skipped when chromium is not installed).
  add_test(NAME test_report_chromium COMMAND ${NRF_PYTHON}
    ${CMAKE_SOURCE_DIR}/tests/test_report_chromium.py $<TARGET_FILE:test_report>)
  set_tests_properties(test_report_chromium PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300)
  # The viewer: raw-socket protocol test, and the page in headless Chromium through Selenium
  # (skipped without chromium, chromium-driver or python3-selenium); the browser test writes the
  # README's screenshot to the build folder.
  add_test(NAME test_viewer_protocol COMMAND ${NRF_PYTHON}
    ${CMAKE_SOURCE_DIR}/tests/test_viewer_protocol.py $<TARGET_FILE:nerfc>)
  add_test(NAME test_viewer COMMAND ${NRF_PYTHON} ${CMAKE_SOURCE_DIR}/tests/test_viewer.py
    $<TARGET_FILE:nerfc>)
  set_tests_properties(test_viewer_protocol test_viewer PROPERTIES TIMEOUT 1200)
  set_tests_properties(test_viewer PROPERTIES ENVIRONMENT
    "NRF_VIEWER_SCREENSHOT=${CMAKE_BINARY_DIR}/viewer_screenshot.png")
  # The baked asset end to end, its page in headless Chromium (WebGL2 through SwiftShader)
  # against the CPU renderer (the browser part skipped without chromium, chromium-driver or
  # python3-selenium).
  add_test(NAME test_baked_browser COMMAND ${NRF_PYTHON}
    ${CMAKE_SOURCE_DIR}/tests/test_baked_browser.py $<TARGET_FILE:nerfc>)
  set_tests_properties(test_baked_browser PROPERTIES TIMEOUT 600)
  # export mesh end to end: glTF validated (npm gltf-validator), loaded by three.js in headless
  # Chromium, PLY / OBJ read back (skipped without node, the npm tools, chromium or selenium).
  add_test(NAME test_mesh_gltf COMMAND ${NRF_PYTHON} ${CMAKE_SOURCE_DIR}/tests/test_mesh_gltf.py
    $<TARGET_FILE:nerfc>)
  set_tests_properties(test_mesh_gltf PROPERTIES TIMEOUT 900)
  # The fuzz targets' entry points over the seed corpus and past findings (fuzz/regress/).
  foreach(t image npy nrf transforms blender camera_path colmap_text colmap_bin)
    set(src ${CMAKE_SOURCE_DIR}/fuzz/fuzz_${t}.c)
    if(t MATCHES "^colmap_")
      set(src ${CMAKE_SOURCE_DIR}/fuzz/fuzz_colmap.c)
    endif()
    add_executable(replay_${t} ${src} ${CMAKE_SOURCE_DIR}/fuzz/replay_main.c)
    target_link_libraries(replay_${t} PRIVATE nrf)
    if(t STREQUAL "colmap_bin")
      target_compile_definitions(replay_${t} PRIVATE FUZZ_COLMAP_BIN)
    endif()
    add_test(NAME fuzz_replay_${t} COMMAND replay_${t} ${CMAKE_SOURCE_DIR}/fuzz/corpus/${t}
      ${CMAKE_SOURCE_DIR}/fuzz/regress/${t})
  endforeach()
  # Every .nrf input must reach the code behind the checksums (fuzzing builds skip them, so
  # saved findings carry stale ones: python3 fuzz/fix_checksums.py FILE). The loader's verdicts
  # are printed, and a checksum mismatch among them fails the test.
  set_tests_properties(fuzz_replay_nrf PROPERTIES ENVIRONMENT NRF_FUZZ_VERBOSE=1
    FAIL_REGULAR_EXPRESSION "checksum mismatch")
  file(GLOB NRF_PY_TESTS CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/test_cli*.py
    ${CMAKE_SOURCE_DIR}/tests/test_resume.py ${CMAKE_SOURCE_DIR}/tests/test_hostile.py)
  foreach(src ${NRF_PY_TESTS})
    get_filename_component(name ${src} NAME_WE)
    add_test(NAME ${name} COMMAND ${NRF_PYTHON} ${src} $<TARGET_FILE:nerfc>)
  endforeach()
  # Several processes under mpirun (skipped when MPI is not compiled in or mpirun is missing).
  # nerfc_nompi: the same commands with core/dist.c compiled as a build without MPI compiles it,
  # for the refusal of a launcher's job of several processes.
  if(MPI_C_FOUND)
    add_executable(nerfc_nompi $<TARGET_OBJECTS:nrf_cli> ${CMAKE_SOURCE_DIR}/tests/tools/dist_nompi.c)
    target_link_libraries(nerfc_nompi PRIVATE nrf)
    set(NRF_NOMPI_NERFC $<TARGET_FILE:nerfc_nompi>)
  else()
    set(NRF_NOMPI_NERFC $<TARGET_FILE:nerfc>)
  endif()
  add_test(NAME test_mpi COMMAND ${NRF_PYTHON} ${CMAKE_SOURCE_DIR}/tests/test_mpi.py
    $<TARGET_FILE:nerfc> $<TARGET_FILE:model_diff> ${NRF_NOMPI_NERFC})
  set_tests_properties(test_mpi PROPERTIES TIMEOUT 600)
  # A test that cannot run (data, a program or a CPU feature missing) exits 77 and CTest reports
  # it as skipped, never as passed: every test, C and Python.
  get_property(NRF_ALL_TESTS DIRECTORY PROPERTY TESTS)
  set_tests_properties(${NRF_ALL_TESTS} PROPERTIES SKIP_RETURN_CODE 77)
endif()

# libFuzzer targets (fuzz/README.md): configure with CC=clang and -DNRF_FUZZ=ON.
option(NRF_FUZZ "build the libFuzzer targets in fuzz/ (clang only)" OFF)
if(NRF_FUZZ)
  if(NOT CMAKE_C_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "NRF_FUZZ needs clang (CC=clang)")
  endif()
  foreach(t image npy nrf transforms blender camera_path colmap_text colmap_bin)
    set(src ${CMAKE_SOURCE_DIR}/fuzz/fuzz_${t}.c)
    if(t MATCHES "^colmap_")
      set(src ${CMAKE_SOURCE_DIR}/fuzz/fuzz_colmap.c)
    endif()
    add_executable(fuzz_${t} ${src})
    target_link_libraries(fuzz_${t} PRIVATE nrf)
    target_compile_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
    if(t STREQUAL "colmap_bin")
      target_compile_definitions(fuzz_${t} PRIVATE FUZZ_COLMAP_BIN)
    endif()
  endforeach()
endif()
