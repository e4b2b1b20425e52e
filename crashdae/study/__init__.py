"""Studies behind `crashdae study ...`; scripts in studies/ call these."""
