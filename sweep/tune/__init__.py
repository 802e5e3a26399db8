"""`sweep tune`: fit traced parameters of a model by gradient search (optax) through its evaluate().

The study's [fixed] table gives the one configuration; [tune] names what to tune:

    [tune]
    optimizer = "adam"          # any optax factory taking learning_rate: adam, adamw, sgd, ...
    learning_rate = 0.05
    lr_schedule = "cosine"      # "constant" (default), "cosine" or "exponential" down to lr_final_fraction of
    lr_final_fraction = 0.1     #   learning_rate at the last update (set on the optimiser state by the host)
    clip_norm = 1.0             # the gradient's global norm (optimisation space) clipped to this before the
                                #   optimizer (default: no clip)
    steps = 60
    restarts = 4                # run in parallel (vmapped); restart 0 starts at init, the others spread
    seed = 0                    #   uniformly (in log space where log = true) inside the bounds
    objective = "fit_trace"     # or "settle", or "steady" (robust over a sampled batch: see sweep/tune/steady.py)
    channels = ["pitch_deg"]    # trace channels compared (fit_trace) / settled (settle: the first);
                                #   default: the first trace channel that is not the time channel
    target = "data/flight.csv"  # file with the time channel (the model's time_trace, e.g. t_s) and the
                                #   channels, or a table of traced parameter values:
    # target = { damping = 20.0 }  which simulates the target trace with the model itself
    penalty_weight = 0.0        # settle: weight of sum((p / high)^2), see `settle_loss`
    settle_to = 0.0             # settle: the value the channel should settle to (default: its final mean)
    gradient = "auto"           # "forward" (one jvp per tuned number), "reverse", or "auto": forward for
                                #   up to two tuned numbers, reverse above (spec.FORWARD_MAX_NUMBERS)
    [tune.params]
    damping = { init = 5.0, low = 0.5, high = 100.0, log = true }
    # a vector parameter: { init = [...], low = . or [...], high = . or [...] }, tuned element by element
    # scale = 10.0: a linear parameter optimised as p / scale (one learning rate for numbers of other sizes)

Parameters are optimised in log space where log = true (the default for positive bounds) and projected
back into [low, high] after every step (optax.projections.projection_box). A non-finite loss or gradient
skips that restart's update (optax.apply_if_finite: its parameters and optimiser state are kept, the
history row says `skipped`) instead of corrupting the state.

The gradient is forward mode (`jax.jvp`, one per tuned number, vmapped) for a few tuned numbers: no
linearisation, residuals or transpose of the rollout's scans, so a program a third the size of reverse
mode's to trace and compile (bench/NOTES.md, "Tune compile time"); reverse mode (`jax.value_and_grad`) for
more, where one backward pass beats a jvp per number.

The whole tune is one compiled program (loss, gradient, traces and the optax update of every restart),
called once per step; the target trace and the figures' traces come out of it too. Every number (the
configuration's traced values, bounds, weights, target, learning rate, steps) is an argument of it, so a
tune that changes only numbers reuses the compiled program (and the persistent compile cache).

Like `sweep run`, `sweep tune` takes overrides (`tune.steps=5 fixed.duration_s=2 tune.learning_rate=0.1
tune.params.damping.init=10`) and writes a manifest; `sweep show`, `ls`, `report` and `compare` read its
output (sweep/tune/output.py lists the files).

Modules: objectives (the registry of objectives: add one there), spec (the [tune] table -> TuneSpec),
target (a target file; the simulated target), objective (the loss and its program inputs), steady (the
steady objective, registered in objectives: its keys, the batch of conditions, the loss), designs (its
outputs: the design table against the model's baselines, the held-out table, forward.toml), alone (its
designs tuned over some of the parameters alone, by the tune's program), optimise (the compiled step and the
optax loop), progress (the bar), xla_log (XLA's alarms off the terminal), output (the folder and its
manifest), figure (loss.png, path.png, fit.png), summary (show, ls, compare), report (the page), run (the
command).
"""
from .objective import Objective, StepInputs, make_objective
from .objectives import OBJECTIVES, LossContext, ObjectiveKind, register, settle_loss, trace_loss
from .optimise import Search, optimise
from .output import is_tune_output
from .run import tune
from .spec import TuneSpec, TunedParam, parse_tune
from .target import load_target_file

__all__ = ["OBJECTIVES", "LossContext", "Objective", "ObjectiveKind", "Search", "StepInputs", "TuneSpec",
           "TunedParam", "is_tune_output", "load_target_file", "make_objective", "optimise", "parse_tune",
           "register", "settle_loss", "trace_loss", "tune"]
