"""contrack.datasets"""
