"""``ftc-monitor``: a ground-station view of a service's Zenoh status and alerts."""
