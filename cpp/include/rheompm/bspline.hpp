// Quadratic B-spline interpolation weights (paper sec. 6.1) for one particle, per axis.
#pragma once
#include <cmath>

#include "rheompm/real.hpp"

namespace rheompm {

// Weights w[a][k] and derivatives dw[a][k] (per unit length) along axis a for nodes base[a] + k.
struct Stencil {
  int base[3];
  Real w[3][3];
  Real dw[3][3];
};

// X is the particle position in grid units relative to node 0.
RHEOMPM_HD Stencil quadratic_stencil(const Real X[3], Real inv_dx) {
  Stencil s;
  for (int a = 0; a < 3; ++a) {
    const int b = static_cast<int>(std::floor(X[a] - Real(0.5)));
    const Real fx = X[a] - b;  // in [0.5, 1.5)
    s.base[a] = b;
    s.w[a][0] = Real(0.5) * (Real(1.5) - fx) * (Real(1.5) - fx);
    s.w[a][1] = Real(0.75) - (fx - 1) * (fx - 1);
    s.w[a][2] = Real(0.5) * (fx - Real(0.5)) * (fx - Real(0.5));
    s.dw[a][0] = (fx - Real(1.5)) * inv_dx;
    s.dw[a][1] = -2 * (fx - 1) * inv_dx;
    s.dw[a][2] = (fx - Real(0.5)) * inv_dx;
  }
  return s;
}

// Gradient (per unit length) of the weight w[0][i] w[1][j] w[2][k] of node base + (i, j, k).
RHEOMPM_HD void weight_gradient(const Stencil& s, int i, int j, int k, Real g[3]) {
  g[0] = s.dw[0][i] * s.w[1][j] * s.w[2][k];
  g[1] = s.w[0][i] * s.dw[1][j] * s.w[2][k];
  g[2] = s.w[0][i] * s.w[1][j] * s.dw[2][k];
}

// The pressure stencils of the partitioned scheme (docs/derivations.md, "Partitioned GS4").
struct PressureStencil {
  int base[3];
  int step;     // corner (i, j, k) is the node base + step (i, j, k)
  int corners;  // per axis
  Real w[3][2];
};

// Trilinear weights on the grid of every second node (spacing 2 dx): continuous in the particle's
// position, one order and one refinement below the quadratic B-spline velocity (docs/derivations.md).
RHEOMPM_HD PressureStencil coarse_linear_stencil(const Real X[3]) {
  PressureStencil s;
  s.step = 2;
  s.corners = 2;
  for (int a = 0; a < 3; ++a) {
    const int b = static_cast<int>(std::floor(Real(0.5) * X[a]));
    const Real f = Real(0.5) * X[a] - b;
    s.base[a] = 2 * b;
    s.w[a][0] = 1 - f;
    s.w[a][1] = f;
  }
  return s;
}

// Cell-constant (P0): the cell holding X, named by its base node, with weight 1.
RHEOMPM_HD PressureStencil cell_stencil(const Real X[3]) {
  PressureStencil s;
  s.step = 1;
  s.corners = 1;
  for (int a = 0; a < 3; ++a) {
    s.base[a] = static_cast<int>(std::floor(X[a]));
    s.w[a][0] = 1;
    s.w[a][1] = 0;
  }
  return s;
}

}  // namespace rheompm
