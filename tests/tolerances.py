"""One table of test tolerances, per quantity (and per solver where it matters).

Every test compares against these names; a tolerance is changed here, with the
reason, never widened inside a test.
"""

TOL = {
    # --- core synthesis ---
    "riccati_residual_rel": 1e-9,   # ||ARE(X)|| / (||A||·||X|| + ||X B||² + ||C||²)
    "eps_max_routes_rel": 1e-9,     # Riccati vs Hankel-norm eps_max
    "gamma_vs_slycot_rel": 1e-4,    # gamma_min vs slycot gamma-iteration (its own tol is 1e-6 abs-ish)
    "paper_eps_max_abs": 5e-6,      # vs 0.712088 (independent scipy-Riccati and SLICOT computation, docs/design.md "The paper's example")
    "paper_K_freqresp_rel": 5e-3,   # eq. (21) printed to 3-5 significant figures
    "ncf_inner_abs": 1e-9,          # |N|^2 + |M|^2 - 1 on a grid
    "norm_sweep_rel": 1e-6,         # achieved norm <= gamma, frequency sweep slack
    "discrete_vs_bilinear_rel": 1e-7,
    # --- simulation, friction, describing functions ---
    "sim_vs_solve_ivp_abs": 1e-9,   # rad: closed-form/RK4 simulator vs solve_ivp at rtol 1e-12 (measured ~1e-10)
    "sim_refine_abs": 1e-9,         # rad: stribeck_steps 16 vs 256 (measured ~1e-10)
    "lugre_refine_abs": 2e-6,       # rad: LuGre ROS2, 64 vs 256 substeps per sample (measured 9e-7)
    "df_saturation_abs": 1e-9,      # eq. (17) vs control.describing_function (numerical quadrature)
    "df_crossing_rel": 1e-4,        # L(jw) = -1/N(A) solved on python-control's grid: exact crossover is sqrt(2)
    "df_sim_frequency_rel": 0.02,   # simulated limit-cycle frequency vs the prediction within 2 %
    "df_sim_amplitude_rel": 0.15,   # DF amplitude is approximate (harmonics neglected)
    "friction_gain_approx_rel": 1e-3,  # eq. (15) where |GK| > 1e3
    "batch_vs_single_abs": 1e-12,   # rad: batched numpy runs vs the per-run loop (rounding only)
    "realization_abs": 1e-9,        # rad: K as state space vs as transfer function, ideal sensor
    # --- tuning, differentiable synthesis, twin ---
    "casadi_vs_ncfsyn_rel": 1e-9,      # CasADi synthesis == ncfsyn (measured <= 1e-13)
    "casadi_grad_fd_rel": 1e-6,        # AD vs central FD, h = 1e-5 relative (FD truncation ~1e-9 measured)
    "twin_sensitivity_rel": 1e-12,     # forward sensitivities propagated with the state vs CasADi AD (measured 9e-16)
    "spectral_radius_rel": 1e-12,      # Rayleigh/restriction value vs numpy eigvals
    "twin_linear_abs": 1e-9,           # rad: twin without friction/saturation vs linear ZOH loop (RK4, 2 substeps: 1.4e-10)
    "twin_exact_trajectory_abs": 5e-6, # rad: twin at v = 1e-5 rad/s vs exact simulator, quintic (measured 2.6e-6)
    "twin_exact_step_abs": 5e-5,       # rad: same, 0.4 rad step (sticking phase: twin creeps, measured 1.8e-5)
    "tune_grad_check": 1e-4,           # grad_check_error at the solution
    "pm_routes_abs_deg": 1e-6,         # discrete phase margin: CasADi crossover vs python-control (measured ~1e-9)
    # --- LMI/SDP verification ---
    "lmi_gamma_min_paper_rel": 1e-5,   # required: paper's Gs, LMI vs Riccati gamma_min (measured bracket ~1e-11..5e-10)
    "lmi_gamma_min_general_rel": 1e-4, # required: other plants (MIMO, D != 0, lightly damped, integrators)
    "lmi_hinf_vs_ab13dd_rel": 1e-5,    # required: hinf_norm_lmi vs slycot ab13dd / hinfopt.hinf_norm
    "lmi_upper_slack_rel": 1e-9,       # H∞-norm certificate may sit below ab13dd (tol 1e-12) / hinf_norm by their rounding only
    "lmi_bracket_slack_rel": 1e-11,    # gamma_min bracket may exclude the Riccati value by its rounding only (measured: never; exact X+ gives lower 1e-13 below)
    "lmi_recheck_rel": 1e-7,           # independent re-check of returned matrices at value*(1 + this)
    "tradeoff_pole_rel": 5e-3,         # K_inf poles vs eps (docs/design.md "The paper's example"), printed to 3 significant figures
    "tradeoff_pm_abs_deg": 0.05,       # phase margin (docs/design.md "The paper's example"): 79.0 deg at eps = 0.53
}
TOL.update({"c_vs_python_rel": 1e-12,     # exported C (double) vs a Python recursion, relative to peak |u| (same operations; rounding only)
            "c_vs_simulate_rel": 1e-9,    # C loop fed simulate's errors vs its saturated u (simulate advances stuck spans by matrix powers)
            "c_float_quote_rel": 1e-3})   # C float deviation vs the bound quoted in the generated comment (printed to 4 digits)
TOL.update({  # --- nu-gap, disk margins, reduction (hinfopt.gap, .diskmargin, .reduction)
    "nugap_closed_form_rel": 1e-8,   # vs closed-form chordal peaks (H∞-norm rtol 1e-10 plus NCF rounding)
    "nugap_matlab_rel": 2e-3,        # vs MATLAB gapmetric values printed to 4 digits with its tol 1e-3
    "nugap_symmetry_rel": 1e-8,      # δν(P1,P2) = δν(P2,P1) (Vinnicombe 1993 Thm 4.2)
    "nugap_upper_slack_rel": 1e-8,   # the gridded chordal distance may exceed δν by rounding only
    "nugap_grid_rel": 1e-3,          # a 20001-point log grid gets within 0.1 % of the peak (measured < 1e-5)
    "nugap_discrete_rel": 1e-8,      # discrete δν vs the continuous one through Tustin (exact map)
    "diskmargin_published_abs": 5e-3,  # Seiler et al. 2020 / MATLAB values printed to 2-4 digits
    "diskmargin_grid_rel": 1e-3,     # python-control's gridded disk_margins (dense grid) vs the exact norm
})
TOL.update({"hinf_norm_rel": 1.02e-10})    # hinf_norm bracket width 1e-10 (its rtol) + 2e-12 for the 40-digit witness's golden-section rounding
TOL.update({"hinf_vs_ab13dd_rel": 2e-9})   # SLICOT ab13dd's own error: measured 4.2e-10 below the 40-digit peak at Ts = 1e-5
TOL.update({"sim_linear_vs_control_abs": 1e-10})  # rad: friction-free simulator vs python-control c2d(zoh) + feedback + forced_response (rounding only)
TOL.update({"twin_two_mass_trajectory_abs": 2e-6,  # rad: two-mass twin at v = 1e-5 vs exact simulator, quintic (measured 8.3e-7)
            "twin_two_mass_step_abs": 3e-5})       # rad: same, 0.2 rad step (sticking phases: twin creeps, measured 1.4e-5)
TOL.update({"slicot_printed_abs": 2e-4})           # SLICOT example results are printed to 4 decimals (half a unit 5e-5 per entry, summed over 6 states)
TOL.update({"slicot_printed_margin_rel": 1e-3})    # margin of the printed (rounded) SLICOT controller vs hinfopt's exact one
TOL.update({
    "lmi_realization_bracket_rel": 1e-6,  # required: gamma_min bracket width in every realization (measured <= 3.2e-9 on the realization cases)
    "lmi_realization_norm_rel": 1e-6,     # required: closed-loop norm bound above the Hamiltonian norm in every realization
})
TOL.update({"slicot_printed_entry_abs": 5.0001e-5})  # one SLICOT printed matrix entry: half a unit of the 4th decimal (+ our rounding)
TOL.update({"weights_casadi_rel": 1e-9})  # weight CasADi pairs vs ncfsyn's numeric Gs and K: measured 5.0e-10 for PI-lead x notch (ncfsyn's route multiplies the tf polynomials), <= 9e-13 for the others
TOL.update({"plant_forms_rel": 1e-10})    # problem-file plant vs independent construction: two_mass vs the hand-written tf 4.6e-12 near the 300 rad/s resonance (det = Zm Zl - c^2 cancels), transfer_function 2e-16
TOL.update({  # --- controller reduction (hinfopt.reduction)
    "reduction_balancing_abs": 1e-8,  # ‖ΔF‖∞ of the returned K_r may exceed 2Σσ_i by the rounding of the balancing
                                      # transform, u·‖T‖‖T⁻¹‖ (measured 3.6e-10 with σ_5 = 2.7e-6, σ_1 = 0.56)
})
TOL.update({"stress_sweep_slack_rel": 1e-9})  # stress suite: a dense-sweep peak (a lower bound of the norm) may exceed gamma or 1/margin by rounding only
TOL.update({"two_dof_rounding_abs": 1e-12,    # rad: [K, -K] through the general w = [r; y] path vs the 1-DOF K (ideal sensor; rounding only)
            "ff_floor_residual_rel": 2e-3})  # model feedforward: |θ−r − (h²/24)(…)| / max|(h²/24)(…)|, the O(h⁴) remainder at h = 2 ms (measured 1.5e-3, 16x smaller at 1 ms)
TOL.update({"twodof_gamma_vs_sb10ad_rel": 1e-6})   # 2-DOF / general H∞ gamma_min vs slycot sb10ad (gtol 1e-12; measured <= 7e-10)
TOL.update({"twodof_lmi_bracket_rel": 1e-3})       # Gahinet-Apkarian LMIs feasible at gamma_min(1+δ), infeasible at gamma_min(1−δ)
TOL.update({"badly_conditioned_realization_rel": 1e-6})  # gamma_min / margin of a design on an exact cond-1e6 change of coordinates vs the given one: the shaping W2·G·W1 itself is rounded in those coordinates (measured 4.3e-8 for the two-mass servo with its improper lead weight, 3.1e-5 within the claimed gamma_min_rtol 2.3e-3 for the ZOH Ts = 1 s case)
TOL.update({"twodof_sb10dd_bracket_rel": 1e-2})    # discrete 2-DOF gamma_min: slycot sb10dd admissible at (1+δ)γ_min, refused at (1−δ)γ_min. SB10DD's own admissibility test is limited by its condition estimates near γ_min (measured with numpy 2.4 / scipy 1.17: refused at +1e-3, admissible from +3e-3 with its X-Riccati rcond 1.2e-9; earlier builds admitted +1e-3); γ_min itself is witnessed to 1e-6 by sb10ad (twodof_gamma_vs_sb10ad_rel)
TOL.update({"casadi_2dof_vs_numeric_rel": 1e-8})   # CasADi 2-DOF synthesis vs ncfsyn_2dof: frequency response of K, W_i, K_r(0) (different state coordinates; measured <= 1e-11 on the paper's plant); gamma_min: Newton root vs the bracket's upper end (measured 1.7e-9)
TOL.update({"casadi_2dof_gradient_rel": 1e-5})     # its Jacobian vs central differences (step 1e-6 relative): truncation/rounding of the difference quotient dominate (measured 1.2e-6)
TOL.update({"sim_coulomb_tie_vs_solve_ivp_abs": 1e-11})  # rad: two-mass servo with F_s = F_c on the load (breakaway at a holding force equal to the Coulomb level), 0.2 rad step, vs solve_ivp at rtol 1e-12 (measured 7.7e-14 with q = 0, 5.8e-13 with q = 1e-5)
TOL.update({"casadi_2dof_small_rho_rel": 1e-6})   # the same at rho = 0.01: W_i ~ 1/rho² amplifies rounding in both routes (measured 1.9e-8 on W_i)
