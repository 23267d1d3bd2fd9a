# The paper's 'baseline' (section 4.1): Monodepth2 + weak velocity supervision. Every field not given here has
# the value of r4dyn/train/config.py TrainConfig, whose defaults are the paper's (batch 16, 40 epochs, lr 2e-4 ...).
preset: baseline
notes: {summary: Monodepth2 + weak velocity supervision (paper 'baseline')}
