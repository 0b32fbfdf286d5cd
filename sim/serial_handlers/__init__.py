"""pyserial protocol handlers for simulated devices (``serial.protocol_handler_packages``).

The host appends this package to pyserial's search list through the entry-point group
``orbitrig.serial_handlers``; pyserial then finds ``protocol_<scheme>`` modules here:

- ``icmqsim://NAME?options`` — a simulated serial-to-I²C bridge with an iC-MQ behind it
  (:mod:`orbitrig.sim.serial_handlers.protocol_icmqsim`).
"""
