// The core's scalar type and the host/device qualifier used by every physics header.
#pragma once

#if defined(__CUDACC__)
#define RHEOMPM_HD __host__ __device__ inline
#else
#define RHEOMPM_HD inline
#endif

namespace rheompm {
// Double only: a single-precision build was removed (docs/derivations.md, "Single precision"). The
// alias stays so that the physics headers keep one scalar type name.
using Real = double;
}  // namespace rheompm
