"""The one base of the package's errors: bad input that was refused and changed nothing."""


class SclerpMpcError(ValueError):
    """
    Bad input refused by sclerp_mpc_ros; the message says which value is wrong.

    A ``ValueError``, so a caller that catches ``ValueError`` catches every one of them.
    """
