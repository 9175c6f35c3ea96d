"""MAVLink 2 streaming of a run to ground stations and flight stacks (``testbed stream``).

:mod:`~testbed.stream.source` reads a run directory (or a replay directory:
:mod:`~testbed.stream.replay_dir`; their tables: :mod:`~testbed.stream.rundata`),
:mod:`~testbed.stream.schedule` turns it into the time-ordered packet plan (vehicles, messages, rates), :mod:`~testbed.stream.messages`
and :mod:`~testbed.stream.hil` convert SI values into the common set's fields,
:mod:`~testbed.stream.sender` paces the plan on an absolute schedule over a
:mod:`~testbed.stream.link` (which binds where asked, loopback by default, and hears only
the ground station it talks to and the allowed), writes the ``.tlog`` and answers what ground
stations ask (:mod:`~testbed.stream.handshake`; nothing with ``--read-only``).  :mod:`~testbed.stream.mavlink_env` is the only importer
of pymavlink's dialect.
"""
