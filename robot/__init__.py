"""contrack.robot"""
