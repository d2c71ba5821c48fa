"""contrack.baselines"""
