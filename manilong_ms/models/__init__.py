"""Networks of ManiLong-Shot: a pure-PyTorch PTv3 backbone, region prediction, region matching, state routing."""
