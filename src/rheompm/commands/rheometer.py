"""`rheompm rheometer` (in progress)."""


def register(sub):
    p = sub.add_parser("rheometer", help="(in progress)")
    p.set_defaults(func=lambda args: print("not yet available") or 1)
