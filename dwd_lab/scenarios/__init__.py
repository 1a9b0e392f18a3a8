"""Shipped operator scripts (the console's script format); `dwd demo` runs paper_demo.dwd."""
