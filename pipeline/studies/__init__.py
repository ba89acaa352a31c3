"""The study kinds: how a study's cases are drawn (the sweep, Monte Carlo dispersion,
Sobol' sensitivity, the optimizer's trials). It reads the configuration and storage layers;
the execution layer runs what it plans."""
