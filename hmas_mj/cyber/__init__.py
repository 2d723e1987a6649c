"""Cyber layer: bump masks and the channel (``comms``), the distributed leader observer (``observer``)
and the eavesdroppers that attack it (``eavesdroppers``). No physics, no control."""
