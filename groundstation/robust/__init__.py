"""IQC robustness analysis of the tracking closed loop (paper Sec. V, after Seiler et al. 2019).

:mod:`.lft` builds the uncertain closed loop, :mod:`.iqc` the multipliers and the extended
system, :mod:`.riccati` and :mod:`.sdp` the two routes to the bound ρ*, :mod:`.montecarlo` the
nonlinear check, :mod:`.analysis` one case and :mod:`.batch` the paper's 48 cases.
"""
