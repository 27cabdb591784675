"""Code the tests share (no tests here): tiny runs, policies, stores and SB3 models, the DDP worker."""
