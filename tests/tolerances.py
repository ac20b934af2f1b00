"""One table of test tolerances, per quantity (and per solver where it matters).

Every test compares against these names; a tolerance is changed here, with the
reason, never widened inside a test.
"""

TOL = {
    # --- core synthesis (issue 2) ---
    "riccati_residual_rel": 1e-9,   # ||ARE(X)|| / (||A||·||X|| + ||X B||² + ||C||²)
    "eps_max_routes_rel": 1e-9,     # Riccati vs Hankel-norm eps_max
    "gamma_vs_slycot_rel": 1e-4,    # gamma_min vs slycot gamma-iteration (its own tol is 1e-6 abs-ish)
    "paper_eps_max_abs": 5e-6,      # vs 0.712088 (DESIGN.md, independent computation)
    "paper_K_freqresp_rel": 5e-3,   # eq. (21) printed to 3-5 significant figures
    "ncf_inner_abs": 1e-9,          # |N|^2 + |M|^2 - 1 on a grid
    "norm_sweep_rel": 1e-6,         # achieved norm <= gamma, frequency sweep slack
    "discrete_vs_bilinear_rel": 1e-7,
}
