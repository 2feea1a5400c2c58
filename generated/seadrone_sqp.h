/* SeaDrone MPC fast solver API (SQP and real-time iteration), from `make codegen`.
 * Plain C and libm only. One instance per process (static work memory).
 * Variables are the fast solver's scaled ones (manifest: fast_solver.variable_scale).
 * seadrone_sqp_solve: arrays as seadrone_mpc_solve; returns 0 unless a function evaluation
 * failed; seadrone_sqp_last_converged() says whether it met its tolerances.
 * seadrone_rti_prepare: QP data at w (h[NNZ_H], grad[N_W], jac_g[NNZ_J], g[N_G]).
 * seadrone_rti_qp: solves min 1/2 dw'H dw + grad'dw s.t. lba <= J dw <= uba, lbx <= dw <= ubx
 * with the first `slots` obstacle slots in the QP, and the hazard half-planes if `halfplanes`
 * (what is left out must be inert: slack fixed at zero, row unbounded); returns qrqp's
 * code (0 solved) and, in *violation, the answer's largest violation of the full QP's
 * constraints (NaN if it is not finite).
 * seadrone_rti_ipm: the same QP by the structured interior-point method
 * (design/rti_riccati.py); inert slots and half-planes are found from the bounds. Returns
 * 0 converged, 1 not within its iteration cap, -3 a bound structure it does not take,
 * -4 numerical failure; then use seadrone_rti_qp.
 */
#define SEADRONE_SQP_NNZ_H 362
#define SEADRONE_SQP_NNZ_J 1366

int seadrone_sqp_solve(int max_iter, const double* p, const double* w0, const double* lam_w0,
                       const double* lam_g0, const double* lbw, const double* ubw,
                       const double* lbg, const double* ubg, double* w, double* objective,
                       double* g, double* lam_w, double* lam_g);
int seadrone_sqp_last_iterations(void);
int seadrone_sqp_last_converged(void);
int seadrone_rti_prepare(const double* p, const double* w, double* h, double* grad,
                         double* jac_g, double* g);
int seadrone_rti_qp(int slots, int halfplanes, const double* h, const double* grad,
                    const double* jac_g, const double* lba, const double* uba, const double* lbx,
                    const double* ubx, const double* dw0, const double* lam_x0,
                    const double* lam_a0, double* dw, double* cost, double* lam_a, double* lam_x,
                    double* violation);
int seadrone_rti_ipm(const double* h, const double* grad, const double* jac_g, const double* lba,
                     const double* uba, const double* lbx, const double* ubx, double* dw,
                     double* cost, double* lam_a, double* lam_x, double* violation);
int seadrone_rti_ipm_iterations(void);
int seadrone_rti_nnz_h(void);
int seadrone_rti_nnz_jac_g(void);
int seadrone_rti_max_slots(void);
const char* seadrone_sqp_manifest_id(void);
/* CasADi's compressed-column sparsity of rti_data's outputs (0 h, 1 grad, 2 jac_g, 3 g):
 * [nrow, ncol, colind[ncol+1], row[nnz]]. */
const long long* rti_data_sparsity_out(long long i);
