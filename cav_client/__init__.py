"""The CAV client on the car's Raspberry Pi: trajectory tracking at 50 Hz, the Nano link,
failsafes, status and logs. ``cav_client.core`` is the sans-IO control core; ``cav_client.runner``
is its asyncio adapter; ``udssc-cav`` (``cav_client.cli``) is the program."""

from cav_client import native as _native

_native.guard()  # compiled modules (make native) or the sources: decided before either loads
