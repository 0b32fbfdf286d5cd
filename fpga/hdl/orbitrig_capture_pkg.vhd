-- orbitrig capture core: constants and word builders shared by the core's units.
--
-- The word layout is fpga/SPEC.md section 6 (the same layout fpga/words.py encodes):
--   [63:60] tag; HEADER 1, EDGE 2, ANALOG 3, OVERFLOW 4, HEARTBEAT 5.
-- The identity constants are fpga/registers.py's FIRMWARE_ID and FIRMWARE_VERSION.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

package orbitrig_capture_pkg is

    subtype word_t is std_logic_vector(63 downto 0);
    type word_array_t is array (natural range <>) of word_t;

    constant TAG_HEADER    : std_logic_vector(3 downto 0) := x"1";
    constant TAG_EDGE      : std_logic_vector(3 downto 0) := x"2";
    constant TAG_ANALOG    : std_logic_vector(3 downto 0) := x"3";
    constant TAG_OVERFLOW  : std_logic_vector(3 downto 0) := x"4";
    constant TAG_HEARTBEAT : std_logic_vector(3 downto 0) := x"5";

    constant FORMAT_MAJOR : natural := 1;
    constant FORMAT_MINOR : natural := 0;

    constant CORE_FIRMWARE_ID      : std_logic_vector(31 downto 0) := x"4F524247";  -- "ORBG"
    constant CORE_FIRMWARE_VERSION : std_logic_vector(31 downto 0) := x"00010000";  -- 1.0.0

    constant TIMESTAMP_BITS : natural := 60;
    constant EVENT_TS_BITS  : natural := 40;
    constant COUNT_BITS     : natural := 24;  -- dropped count carried by an OVERFLOW word

    -- Bits needed to hold the values 0 .. n.
    function bits_for(n : natural) return positive;

    -- Width of the analog input bus: 16 bits per channel; one unused bit when there is none, so
    -- the port never has a null range (LabVIEW cannot map an empty vector).
    function ai_width(n_analog : natural) return positive;

    -- Counting the 1 bits of a vector (up to 32 bits) in two steps, so that a register can sit
    -- between them: the count of each 4-bit group (one LUT per bit), then the sum of the
    -- groups' counts (a balanced tree of small adders).
    constant COUNT_SUM_BITS : natural := 6;
    subtype group_count_t is unsigned(2 downto 0);
    type group_counts_t is array (natural range <>) of group_count_t;
    function n_groups(bits : positive) return positive;
    function group_counts(v : std_logic_vector) return group_counts_t;
    function sum_counts(c : group_counts_t) return unsigned;

    function header_word(n_digital, n_analog, clock_hz : natural) return word_t;
    function heartbeat_word(t : unsigned(TIMESTAMP_BITS - 1 downto 0)) return word_t;
    function overflow_word(count : unsigned(COUNT_BITS - 1 downto 0);
                           first36 : std_logic_vector(35 downto 0)) return word_t;
    function analog_word(channel : natural; code : std_logic_vector(15 downto 0);
                         t40 : std_logic_vector(EVENT_TS_BITS - 1 downto 0)) return word_t;
    function edge_word(channel : natural; level : std_logic; seq : unsigned(14 downto 0);
                       t40 : std_logic_vector(EVENT_TS_BITS - 1 downto 0)) return word_t;

end package;

package body orbitrig_capture_pkg is

    function bits_for(n : natural) return positive is
        variable b : positive := 1;
    begin
        while (2 ** b) <= n loop
            b := b + 1;
        end loop;
        return b;
    end function;

    function ai_width(n_analog : natural) return positive is
    begin
        if n_analog = 0 then
            return 1;
        end if;
        return 16 * n_analog;
    end function;

    function n_groups(bits : positive) return positive is
    begin
        return (bits + 3) / 4;
    end function;

    function group_counts(v : std_logic_vector) return group_counts_t is
        type count_table_t is array (0 to 15) of natural range 0 to 4;
        constant NIBBLE_COUNT : count_table_t := (0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4);
        constant N : positive := n_groups(v'length);
        variable padded : std_logic_vector(4 * N - 1 downto 0) := (others => '0');
        variable out_c  : group_counts_t(0 to N - 1);
    begin
        padded(v'length - 1 downto 0) := v;
        for g in 0 to N - 1 loop
            out_c(g) := to_unsigned(NIBBLE_COUNT(to_integer(unsigned(padded(4 * g + 3 downto 4 * g)))),
                                    3);
        end loop;
        return out_c;
    end function;

    function sum_counts(c : group_counts_t) return unsigned is
        constant N : positive := c'length;
        type sum_array_t is array (0 to N - 1) of unsigned(COUNT_SUM_BITS - 1 downto 0);
        variable sums : sum_array_t;
    begin
        for g in 0 to N - 1 loop
            sums(g) := resize(c(c'low + g), COUNT_SUM_BITS);
        end loop;
        -- pairwise, 1, 2 then 4 groups apart: sums(0) ends with the total of up to 8 groups
        for level in 0 to 2 loop
            for i in 0 to N - 1 loop
                if i mod (2 ** (level + 1)) = 0 and i + 2 ** level < N then
                    sums(i) := sums(i) + sums(i + 2 ** level);
                end if;
            end loop;
        end loop;
        return sums(0);
    end function;

    function header_word(n_digital, n_analog, clock_hz : natural) return word_t is
        variable w : word_t := (others => '0');
    begin
        w(63 downto 60) := TAG_HEADER;
        w(59 downto 56) := std_logic_vector(to_unsigned(FORMAT_MAJOR, 4));
        w(55 downto 52) := std_logic_vector(to_unsigned(FORMAT_MINOR, 4));
        w(51 downto 47) := std_logic_vector(to_unsigned(n_digital, 5));
        w(46 downto 43) := std_logic_vector(to_unsigned(n_analog, 4));
        w(42 downto 11) := std_logic_vector(to_unsigned(clock_hz, 32));
        return w;
    end function;

    function heartbeat_word(t : unsigned(TIMESTAMP_BITS - 1 downto 0)) return word_t is
    begin
        return TAG_HEARTBEAT & std_logic_vector(t);
    end function;

    function overflow_word(count : unsigned(COUNT_BITS - 1 downto 0);
                           first36 : std_logic_vector(35 downto 0)) return word_t is
    begin
        return TAG_OVERFLOW & std_logic_vector(count) & first36;
    end function;

    function analog_word(channel : natural; code : std_logic_vector(15 downto 0);
                         t40 : std_logic_vector(EVENT_TS_BITS - 1 downto 0)) return word_t is
    begin
        return TAG_ANALOG & std_logic_vector(to_unsigned(channel, 4)) & code & t40;
    end function;

    function edge_word(channel : natural; level : std_logic; seq : unsigned(14 downto 0);
                       t40 : std_logic_vector(EVENT_TS_BITS - 1 downto 0)) return word_t is
    begin
        return TAG_EDGE & std_logic_vector(to_unsigned(channel, 4)) & level
               & std_logic_vector(seq) & t40;
    end function;

end package body;
