"""`rheompm run` (in progress)."""


def register(sub):
    p = sub.add_parser("run", help="(in progress)")
    p.set_defaults(func=lambda args: print("not yet available") or 1)
