"""The paper's experiments (section 3), the learner arena, sweeps, statistics, figures and
reports."""
