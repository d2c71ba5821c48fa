"""contrack.sim"""
