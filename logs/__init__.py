"""What happened: MCAP flight logs with Foxglove schemas, their reader and the Rerun layout.

Never imports ``groundstation`` (see DESIGN.md).
"""
