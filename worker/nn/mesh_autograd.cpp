#include "worker/nn/mesh_autograd.h"

#include <torch/autograd.h>
#include <torch/torch.h>

namespace meshattn::nn {
namespace {

using RowMajorF = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using RowMajorD = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

torch::Tensor applyRaw(const SparseF& A, const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 2 && x.size(0) == A.cols(), "sparse operator is ", A.rows(), " x ", A.cols(),
              " but the input is ", x.sizes());
  const torch::Tensor xf = x.to(torch::kFloat32).contiguous();
  torch::Tensor y = torch::empty({A.rows(), x.size(1)}, xf.options());
  Eigen::Map<const RowMajorF> X(xf.data_ptr<float>(), xf.size(0), xf.size(1));
  Eigen::Map<RowMajorF> Y(y.data_ptr<float>(), y.size(0), y.size(1));
  Y.noalias() = A * X;  // row-major sparse times dense: Eigen parallelises over rows
  return y.to(x.scalar_type());
}

// Operators travel through autograd's saved data as capsules.
struct Holder : torch::CustomClassHolder {
  explicit Holder(std::shared_ptr<const SparseF> m) : matrix(std::move(m)) {}
  std::shared_ptr<const SparseF> matrix;
};

class SparseApplyFunction : public torch::autograd::Function<SparseApplyFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& x,
                               std::shared_ptr<const SparseF> A, std::shared_ptr<const SparseF> At) {
    ctx->saved_data["At"] = c10::IValue::make_capsule(c10::make_intrusive<Holder>(At));
    return applyRaw(*A, x);
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    auto holder = c10::static_intrusive_pointer_cast<Holder>(ctx->saved_data["At"].toCapsule());
    return {applyRaw(*holder->matrix, grads[0]), torch::Tensor(), torch::Tensor()};
  }
};

// One pass converts the float rows to double columns and one converts the solution back.
torch::Tensor solveRaw(const geometry::PoissonSolver& solver, const torch::Tensor& b, bool adjoint) {
  TORCH_CHECK(b.dim() == 2 && b.size(0) == solver.size(), "Poisson solve: right-hand side must be [", solver.size(),
              ", C], got ", b.sizes());
  const bool single = b.scalar_type() == torch::kFloat32;
  const torch::Tensor bc = single ? b.contiguous() : b.to(torch::kFloat64).contiguous();
  const Eigen::MatrixXd B =
      single ? Eigen::MatrixXd(Eigen::Map<const RowMajorF>(bc.data_ptr<float>(), bc.size(0), bc.size(1)).cast<double>())
             : Eigen::MatrixXd(Eigen::Map<const RowMajorD>(bc.data_ptr<double>(), bc.size(0), bc.size(1)));
  const Eigen::MatrixXd U = adjoint ? solver.solveAdjoint(B) : solver.solve(B);
  if (single) {
    torch::Tensor u = torch::empty({U.rows(), U.cols()}, torch::kFloat32);
    Eigen::Map<RowMajorF>(u.data_ptr<float>(), U.rows(), U.cols()) = U.cast<float>();
    return u;
  }
  torch::Tensor u = torch::empty({U.rows(), U.cols()}, torch::kFloat64);
  Eigen::Map<RowMajorD>(u.data_ptr<double>(), U.rows(), U.cols()) = U;
  return u.to(b.scalar_type());
}

struct SolverHolder : torch::CustomClassHolder {
  explicit SolverHolder(std::shared_ptr<const geometry::PoissonSolver> s) : solver(std::move(s)) {}
  std::shared_ptr<const geometry::PoissonSolver> solver;
};

class PoissonSolveFunction : public torch::autograd::Function<PoissonSolveFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& b,
                               std::shared_ptr<const geometry::PoissonSolver> solver) {
    ctx->saved_data["solver"] = c10::IValue::make_capsule(c10::make_intrusive<SolverHolder>(solver));
    return solveRaw(*solver, b, /*adjoint=*/false);
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    auto holder = c10::static_intrusive_pointer_cast<SolverHolder>(ctx->saved_data["solver"].toCapsule());
    return {solveRaw(*holder->solver, grads[0], /*adjoint=*/true), torch::Tensor()};
  }
};

}  // namespace

torch::Tensor sparseApply(const std::shared_ptr<const SparseF>& A, const std::shared_ptr<const SparseF>& At,
                          const torch::Tensor& x) {
  TORCH_CHECK(A && At, "sparseApply: operator missing");
  return SparseApplyFunction::apply(x, A, At);
}

torch::Tensor poissonSolve(const std::shared_ptr<const geometry::PoissonSolver>& solver, const torch::Tensor& b) {
  TORCH_CHECK(solver, "poissonSolve: no solver");
  return PoissonSolveFunction::apply(b, solver);
}

}  // namespace meshattn::nn
