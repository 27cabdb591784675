"""Results store and leaderboard: evaluation rows -> aggregated CSV (pandas)."""
