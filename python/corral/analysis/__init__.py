"""`corral.analysis`: the thesis' measures on any Corral export, the original recordings and
the mean human trajectories (ch. 3-7, appendix A). See docs/analysis.md.

- `similarity`: DTW (sum of Euclidean distances along the alignment), discrete Fréchet, Hausdorff.
- `trajectories`: trim at the last influence, resample to 1,000 points, mean path, 90 % band,
  coverage, DTW/1000 error (ch. 3.2, table 4.1).
- `traces`: weighted and binary trace maps, traces, leave-one-out scores (ch. 5-6, table 5.2).
- `overlap`: target-selection overlap, algorithm 1 and the published code's convention.
- `policies`: the 36 offline policies (Rust, `corral_sim::offline`) scored as table 5.1.
- `fit`: simulated vs mean human paths; SLSQP fits of the DPMP parameters (ch. 4.1.4).
- `data`: loaders; `figures`: matplotlib figures; `report`: the whole study at once.
- `refdata`: where the reference data comes from (the condition files and mean human
  trajectories compiled into the extension; the recordings and models from a checkout).
- `aa_overlap`: each AA's decision overlap beside an SCA partner, with SCA and with the recorded
  humans (ch. 7.3.1; `python -m corral.analysis.aa_overlap`).

CLI: `python -m corral.analysis {similarity,report,policies,simerror,fit} ...`.
"""

from .similarity import dtw, frechet, hausdorff, measures

__all__ = ["dtw", "frechet", "hausdorff", "measures"]
