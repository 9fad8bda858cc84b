"""Study layer (numpy + the runtime): Monte-Carlo sweeps, chattering studies, figures, benchmarks, and the
verdict of every run against its requirements (:mod:`hybridgen.study.verdict`)."""
