/* core/dist.c as a build without MPI compiles it (cmake -DNRF_MPI=OFF), linked with the same
 * command sources into nerfc_nompi, so that tests/test_mpi.py checks from an MPI build what a
 * build without MPI does when a launcher starts several processes. */
#undef NRF_HAVE_MPI
#include "core/dist.c"
