"""PIL (``--controller pil``): the motion-controller image that ``make firmware`` builds, on
gpsim, in lock-step with the float motor plant and the host build of the two axis
controllers, joined by real axis-link frames on its UART; the PC side talks to it by real
frames on its PC UART. ``loop`` is the lock-step, ``run`` the scenario runner. See
docs/pil-loop.md."""
