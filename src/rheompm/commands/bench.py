"""`rheompm bench` (in progress)."""


def register(sub):
    p = sub.add_parser("bench", help="(in progress)")
    p.set_defaults(func=lambda args: print("not yet available") or 1)
