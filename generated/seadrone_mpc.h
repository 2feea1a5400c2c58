/* SeaDrone MPC generated solver API. Written by `make codegen`; do not edit.
 *
 * One solver instance per process (work memory is static). Return codes of
 * seadrone_mpc_solve: 0 solved, 1 failed, 2 iteration or time limit, -1 no memory.
 * Arrays: p[N_P], w0/lbw/ubw/w/lam_w0/lam_w[N_W], lbg/ubg/g/lam_g0/lam_g[N_G].
 * This file is read by cffi as it stands: plain C types and integer #defines only.
 */
#define SEADRONE_MPC_N_W 286
#define SEADRONE_MPC_N_G 306
#define SEADRONE_MPC_N_P 381
#define SEADRONE_MPC_HORIZON 20
#define SEADRONE_MPC_OBSTACLE_SLOTS 5
#define SEADRONE_MPC_HALFPLANES 4

int seadrone_mpc_solve(int warm, const double* p, const double* w0, const double* lam_w0,
                       const double* lam_g0, const double* lbw, const double* ubw,
                       const double* lbg, const double* ubg, double* w, double* objective,
                       double* g, double* lam_w, double* lam_g);
int seadrone_mpc_last_iterations(void);
int seadrone_mpc_last_ipopt_status(void);
/* Stop the next solves once CLOCK_MONOTONIC passes monotonic_s (0: no deadline); whether
 * the last solve was stopped so. */
void seadrone_mpc_set_deadline(double monotonic_s);
int seadrone_mpc_last_deadline_hit(void);
/* The warm solves' structured KKT factorisation (design/kkt_ldl.c), counted since load:
 * which = 0 sparse factorisations, 1 dense fallbacks, 2 singular, 3 analyses made,
 * 4 analyses reused; 5: 1 when the last warm solve used it (0: MUMPS). */
int seadrone_mpc_kkt_count(int which);
int seadrone_mpc_n_w(void);
int seadrone_mpc_n_g(void);
int seadrone_mpc_n_p(void);
const char* seadrone_mpc_manifest_id(void);
