"""The fleet history: every finished session of every block in one database, the drift of each
block's calibration over its life, and the check a new session's review makes against it.

* :mod:`.entry`: one stored session (plain data) and how a record folder becomes one;
* :mod:`.schema`: the tables and their versioned migrations (SQLAlchemy Core, SQLite or PostgreSQL);
* :mod:`.store`: the store (one transaction per session, idempotent by the record's digest);
* :mod:`.trend`: the pure trend and prediction math (numpy arrays in, numbers out);
* :mod:`.check`: the pure decision of a review that knows the block (a jump, a calibration due).

Importing this package imports neither SQLAlchemy nor numpy: each module imports what it needs.
"""
