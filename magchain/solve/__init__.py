"""The forward statics: the methods and their registry, the stability test, KKT responses,
continuation and sensitivities."""
