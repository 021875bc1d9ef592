"""The pre-launch session: the runner and its phases, identity checks, the review, the write-back, the
session record and its replay. It talks to the block only through :class:`sinsbench.link.BlockLink`'s interface."""
