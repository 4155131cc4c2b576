"""The hostile-input suite (issue 14): a careless or hostile third party against frischd.

The package's tests talk to a real ``frischd`` subprocess through its own raw
zenoh session and msgpack: no project client code. Every finding class of
issue 14 is one group of parametrized cases, one test id per input:

* ``seq``      — counters: ``seq`` past the wire's bound (2**53) refused ``bad_seq``,
  and no counter the daemon keeps can make a reply or a snapshot unencodable;
* ``rows``     — the smaller ones: 1 x 5 000 000 rows refused ``bad_shape`` before
  decoding, strings/booleans/nulls in rows refused, and the usual malformed puts;
* ``request``  — bad queries: ``?history=-1`` is ``bad_parameter``, ``exist_ok`` with an
  unknown kind is ``unknown_kind``, client mistakes are never ``internal``;
* ``extreme``  — one finite but extreme row (1e200) refused with a code by every kind,
  and the kind still answers (no ``internal``, finite estimate) after good rows;
* ``memory``   — publisher ids and the history ring are bounded: replies and RSS;
* ``replay``   — rejected zero-row messages must not evict a real publisher's position;
* ``slow``     — one legal but expensive session must not freeze the others;
* ``config``   — bad config files: exit status 2, the key named, no traceback;
* ``signals``  — a burst of SIGTERM/SIGINT: bounded stop, status 0, the stop snapshot;
* ``acl``      — the shipped ACL files give each role exactly its verbs;
* ``restore``  — a snapshot record named ``ctl/*`` never becomes a live session.

For each case on the shared daemon (one per module) the harness checks: the
code (a clear one, never ``internal``), the daemon still up, a control
session's ``@estimate`` reply, ``@stats`` reply and snapshot record
byte-identical before and after, and nothing unbounded (RSS growth, reply
sizes). Expected behaviour is the *fixed* behaviour issue 14 asks for.
"""

