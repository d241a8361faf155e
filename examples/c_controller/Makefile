# The C controller: system cc, libcrypto only.
CC ?= cc
CFLAGS ?= -Wall -Wextra -Werror -O2
OUT ?= .

$(OUT)/mtj_ctrl: mtj_ctrl.c
	$(CC) $(CFLAGS) -o $@ $< -lcrypto -lm

clean:
	rm -f $(OUT)/mtj_ctrl

.PHONY: clean
