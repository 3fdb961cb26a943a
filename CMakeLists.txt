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
find_library(OPENBLAS_LIB NAMES openblas REQUIRED)
find_path(OPENBLAS_INC cblas.h PATHS /usr/include/x86_64-linux-gnu/openblas-pthread /usr/include/openblas /usr/include)

# Baseline ISA is plain x86-64; SIMD kernels opt in per function with target attributes
# and are chosen at run time (core/cpu.c), so the binary runs on machines without AVX-512.
add_compile_options(-Wall -Wextra -Werror -D_GNU_SOURCE -fno-math-errno)

file(GLOB NRF_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/*/*.c)
list(FILTER NRF_SOURCES EXCLUDE REGEX ".*/src/cli/.*")
add_library(nrf STATIC ${NRF_SOURCES})
target_include_directories(nrf PUBLIC ${CMAKE_SOURCE_DIR}/src ${CJSON_INCLUDE_DIRS} ${OPENBLAS_INC})
target_link_libraries(nrf PUBLIC OpenMP::OpenMP_C ZLIB::ZLIB PNG::PNG JPEG::JPEG ${CJSON_LIBRARIES}
  ${OPENBLAS_LIB} m)

file(GLOB NRF_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/cli/*.c)
add_executable(nerfc ${NRF_CLI_SOURCES})
target_link_libraries(nerfc PRIVATE nrf)
set_target_properties(nerfc PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

file(GLOB NRF_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/bench/*.c)
foreach(src ${NRF_BENCH_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE nrf)
endforeach()

include(CTest)
if(BUILD_TESTING)
  find_library(CMOCKA_LIB cmocka REQUIRED)
  file(GLOB NRF_TESTS CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/test_*.c)
  foreach(src ${NRF_TESTS})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE nrf ${CMOCKA_LIB})
    add_test(NAME ${name} COMMAND ${name})
    set_tests_properties(${name} PROPERTIES ENVIRONMENT
      "NRF_SHARED_DATA=${CMAKE_SOURCE_DIR}/../shared/data;NRF_SOURCE_DIR=${CMAKE_SOURCE_DIR};NRF_NERFC=$<TARGET_FILE:nerfc>")
  endforeach()
  add_executable(golden_dump ${CMAKE_SOURCE_DIR}/tests/tools/golden_dump.c)
  target_link_libraries(golden_dump PRIVATE nrf)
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
  file(GLOB NRF_PY_TESTS CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/test_cli*.py
    ${CMAKE_SOURCE_DIR}/tests/test_resume.py)
  foreach(src ${NRF_PY_TESTS})
    get_filename_component(name ${src} NAME_WE)
    add_test(NAME ${name} COMMAND ${NRF_PYTHON} ${src} $<TARGET_FILE:nerfc>)
  endforeach()
endif()
