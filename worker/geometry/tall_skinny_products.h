// Tall-skinny products of the Krylov eigensolver, in double precision:
//   C = Q^T W        Q: n x p, W: n x b, C: p x b  (projections onto a basis, Gram matrices)
//   W += alpha Q H   Q: n x p, H: p x b, W: n x b  (subtracting them, forming Ritz vectors)
//   W = W T          T: b x b                      (orthonormalising a block in place)
// with n in the tens of thousands and b a Lanczos block (8 or 16 columns).
//
// A general BLAS packs Q into panels on every call and splits the short dimensions over its
// threads; here Q is read once, in place, rows split over the OpenMP threads. The register tiles
// are 8-double lane groups, built for AVX-512, AVX2 and baseline x86-64 and chosen at run time
// (the machine's OpenBLAS is pinned to its AVX2 kernels). The reference path (kernel_path.h) is
// Eigen's products through BLAS.
#pragma once

#include <Eigen/Core>

namespace meshattn::geometry {

// Q^T W: p x b. Q and W must have the same number of rows.
Eigen::MatrixXd transposeTimes(const Eigen::Ref<const Eigen::MatrixXd>& Q, const Eigen::Ref<const Eigen::MatrixXd>& W);

// W += alpha * Q H. W must not alias Q or H.
void addProduct(Eigen::Ref<Eigen::MatrixXd> W, const Eigen::Ref<const Eigen::MatrixXd>& Q,
                const Eigen::Ref<const Eigen::MatrixXd>& H, double alpha);

// W = W T in place. T: b x b.
void multiplyInPlace(Eigen::Ref<Eigen::MatrixXd> W, const Eigen::Ref<const Eigen::MatrixXd>& T);

}  // namespace meshattn::geometry
