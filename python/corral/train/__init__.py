"""Training Corral's target-selection policies (the `[train]` extra; `rllib` also `[rllib]`).

One entry point, `python -m corral.train COMMAND ...` (`--help` lists the commands; each
command's `--help` its options); each command is a module with `main(argv)`, also run as
`python -m corral.train.MODULE`. docs/training.md is the guide.

Commands, top to bottom (python/.importlinter keeps the imports going down only):

- `throughput` (`throughput.py`), `teacher-noise` (`teacher_noise.py`), `distill-ensemble`
  (`distill_ensemble.py`): measurements and experiments over the trainers below.
- `dagger` (`dagger.py`: the v2 problem, DAgger of `plan` then PPO with `gamma ** dt_s`;
  how the shipped models start), `ensemble`, `select` (`selection.py`), `retime`,
  `rllib` (Ray RLlib PPO, v1 or v2), `ppo-v1` (`ppo_v1.py`: SB3 MaskablePPO on the v1
  problem): independent of each other.
- Shared by those: `nets` (the v2 networks, the ensemble, their ONNX export and checks),
  `runs` (a run's chosen candidate and period, a model played as the server plays it),
  `sb3` (the Rust `VecEnv` as an SB3 `VecEnv`), `curves` (the SVG curves), `options`.
- Below the package: `corral.evaluate`, `corral.export`, `corral.envs`, `corral._corral`
  (also commands here: `evaluate`, `export`).

Importing `corral.train` (or `corral.train.throughput`) imports no training library.
"""
