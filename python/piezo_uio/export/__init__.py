"""Exports for controller builds: the constexpr C++ header."""
