"""``python -m benches``: the bench runner (:mod:`benches._runner`)."""

from benches._runner import main

if __name__ == "__main__":
    raise SystemExit(main())
