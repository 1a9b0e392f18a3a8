"""The lowest layer: errors, notes, provenance and the safety settings every layer shares."""
