"""The controller (paper 2.1): CPG phase oscillators and gaits (baseline layers RG + PF),
periodic DMPs (dynamics adaptation), and the chain CPG -> DMP -> joint targets. Pure JAX."""
