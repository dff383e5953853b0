"""Contacts: detection of contact intervals and identification of the point forces behind them."""
