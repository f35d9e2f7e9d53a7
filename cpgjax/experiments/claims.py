"""What the paper states for each experiment of its section 3, beside which the report puts
our numbers, and the experiments' names in running order."""

PAPER = {
    "reshaping": "Three independent runs converge with similar smooth reward curves (Fig. 6) "
    "but different results (Fig. 7); pitch joints mainly change amplitude, roll joints shift "
    "amplitude, phase and centre.",
    "posture": "Limit-cycle centres of the roll joints (especially hip roll) shift between "
    "postures x0 = 1.03 (31 deg) and 1.08 (28 deg); pitch-joint centres barely move.",
    "transfer": "With the CPG frequency doubled, 5 of 7 learned crawls transfer to the physical "
    "NAO (the x0 = 1.03 ones fail); with pitch amplitudes at 70 %, 7 of 7.",
    "gallop": "PoWER outperforms eNAC in learning speed and final distance (Fig. 12); the rear "
    "legs' stance phase becomes much longer than their swing phase (Fig. 11).",
    "lr_sweep": "alpha = 0.1 is stable; failure rates (< 20 accepted updates) ~20 %, 20 %, 40 % "
    "at alpha = 0.2, 0.3, 0.4; every run fails above 0.5.",
}

EXPERIMENTS = ("reshaping", "posture", "transfer", "gallop", "lr_sweep")
