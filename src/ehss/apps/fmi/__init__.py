"""The FMI 2.0 and 3.0 C headers (BSD-2, LICENSE.txt), shipped inside the FMUs of ehss export."""
