"""score: rows into verdicts: the leaderboard across scenes and the accuracy checks of a run."""
