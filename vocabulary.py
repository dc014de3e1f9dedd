"""The words results files store in their text columns, defined once: the kind of each sample a learner holds
and why each episode scored what it scored. No imports, so that database.py (a leaf) and analysis.py (which
reads results without loading MuJoCo) use the same names as the experiment and the simulation.
"""

# Kinds of sample a robot's learner holds (evaluations.kind of a run file).
OWN = "own"                  # evaluated by this robot: BO point, or the genotype's own controller
REEVALUATED = "reevaluated"  # evaluated by this robot: one of the parent's 5 best, re-run (method reevaluate)
INHERITED = "inherited"      # the parent's sample with the parent's value, a noisy prior (method inherit)

# Why an episode scored what it scored (evaluations.reason; simulation.judge and run_episode decide).
OK, FELL, OUTLIER, UNSTABLE = "ok", "fell", "outlier", "unstable"
REASONS = (OK, FELL, OUTLIER, UNSTABLE)  # OK (scored), FELL (fell off: 0), OUTLIER (> 1 outlier step: 0),
                                         # UNSTABLE (physics failed: 0)


if __name__ == "__main__":  # run by mistake: say what to run instead (exit 2, as for any misuse)
    import sys
    print("vocabulary.py is a module of the package, not a command: "
          "run python reproduce.py (or analysis.py, bench.py, locomotion.py; each with --help)", file=sys.stderr)
    sys.exit(2)
