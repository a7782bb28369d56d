"""Every picture reach draws: stick figures, previews, overlays, charts and the marker sheet.
A leaf: it draws what lower floors hand it and is imported only by the floors above."""
