"""Safety motion envelopes: regions of space, parts of the mechanism, scene frames.

The constraint terms that use them are in :mod:`ccmc.terms.envelope`; docs/envelopes.md
describes the task-file entries (``geometry:``, ``scene:``, ``kind: keep-in`` / ``keep-out``).
"""
