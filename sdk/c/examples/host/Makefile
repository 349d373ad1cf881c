# The host example board. Build the library first, from the repository root:
#   cargo build -p hilrig-board-sdk            (or --release, then make PROFILE=release)
# then run `make` here.
ROOT := ../../../..
PROFILE ?= debug
LIB := $(ROOT)/target/$(PROFILE)/libhilrig.a
CC ?= cc
CFLAGS ?= -std=c11 -Wall -Wextra -Werror -O2
LDLIBS := -lm -lpthread -ldl

pd_board: pd_board.c ../common/pd.c ../common/pd.h ../../include/hilrig.h $(LIB)
	$(CC) $(CFLAGS) -I../../include -I../common -o $@ pd_board.c ../common/pd.c $(LIB) $(LDLIBS)

clean:
	rm -f pd_board

.PHONY: clean
