"""Positioning performance of the cell: ISO 9283 characteristics (the paper's "upcoming work")."""
