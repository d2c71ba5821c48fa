"""contrack.cli"""
