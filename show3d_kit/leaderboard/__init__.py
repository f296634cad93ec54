"""The local leaderboard (``show3d-kit leaderboard``, docs/leaderboard.md): every scored file
kept in a database (SQLite by default, PostgreSQL with the ``postgres`` extra) with its group
sums, ranked with the paired statistics of ``compare``. It may import evaluation/, submission/,
report/ (the page style alone) and the top-level modules, never torch."""
