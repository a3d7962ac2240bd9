# The firmware-in-the-loop harness: simavr running firmware/build-uno/firmware.elf.
#   apt-get install simavr libsimavr-dev libelf-dev
CFLAGS ?= -O2 -Wall -Wextra
sphbench-avr: harness.c
	$(CC) $(CFLAGS) -o $@ $< -lsimavr -lelf -lm

clean:
	rm -f sphbench-avr
