"""Study layer (numpy + the runtime): Monte-Carlo sweeps, chattering studies, figures, benchmarks."""
