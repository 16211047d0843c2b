"""CLI subcommands: each module exposes `register(subparsers)` and sets `func` on its parser.
Commands parse options and call the library; they hold no pipeline logic."""
