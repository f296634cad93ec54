"""The local leaderboard (``show3d-kit leaderboard``, docs/leaderboard.md): every scored file
kept in a database (SQLite by default, PostgreSQL with the ``postgres`` extra) with its group
sums, ranked with the paired statistics of ``compare``; it imports the kit's evaluation,
submission, provenance and report-page modules, never torch."""
