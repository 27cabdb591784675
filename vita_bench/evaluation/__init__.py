"""Evaluation: rollouts in vector envs, success statistics, latency and peak memory."""
