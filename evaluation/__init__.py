"""contrack.evaluation"""
