"""contrack.train"""
