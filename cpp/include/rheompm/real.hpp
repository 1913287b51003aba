// The core's scalar type and the host/device qualifier used by every physics header.
#pragma once

#if defined(__CUDACC__)
#define RHEOMPM_HD __host__ __device__ inline
#else
#define RHEOMPM_HD inline
#endif

namespace rheompm {
#if defined(RHEOMPM_SCALAR_FLOAT)
using Real = float;
#else
using Real = double;
#endif
}  // namespace rheompm
