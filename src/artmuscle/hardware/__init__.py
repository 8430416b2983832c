"""The arm's I/O: the lab's UDP protocol, a simulated I/O module, the host driver and loop.

- :mod:`~artmuscle.hardware.protocol`: datagrams of MODEL.md section 8, strict decoding.
- :mod:`~artmuscle.hardware.module_sim`: the simulated module (UDP server + arm model).
- :mod:`~artmuscle.hardware.driver`: host-side client (initialise, receive, send).
- :mod:`~artmuscle.hardware.loop`: the fixed-rate control loop (timing, I/O, logging).
- :mod:`~artmuscle.hardware.safety`: clamp, slew, limit guard, watchdog, fault bits (pure).
- :mod:`~artmuscle.hardware.feedback`: labels (wrap, reboot), angles and velocities.
- :mod:`~artmuscle.hardware.recorder`: the streamed log, period statistics, tracking error.
- :mod:`~artmuscle.hardware.signals`: SIGINT/TERM/HUP/QUIT end a run like Ctrl-C.
- :mod:`~artmuscle.hardware.controllers`: the ``hold``, ``pi-track``, ``replay:PATH``
  controllers of ``artmuscle run``.

Side effects (sockets, clocks, files) live only here and in the CLI.
"""
