-- The capture core's output FIFO (fpga/SPEC.md section 7): DEPTH words, one write and one read
-- per cycle, first-word-fall-through output.
--
-- The storage is a simple dual-port RAM with a registered read (the form synthesis tools map
-- onto block RAM). The read address is the head after this cycle's pop, so the RAM's output
-- register holds the head word in the next cycle. A word written into a FIFO that is empty
-- after this cycle's pop cannot come out of the RAM in time; it is taken through a one-word
-- bypass register instead. `level` is the occupancy at the start of the cycle; `empty`, `full`
-- and `almost_full` (level >= DEPTH - 1) are registered flags of it, so a decision on them
-- needs no comparator.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

use work.orbitrig_capture_pkg.all;

entity orbitrig_word_fifo is
    generic (
        DEPTH : positive := 1024
    );
    port (
        clk      : in  std_logic;
        reset    : in  std_logic;  -- asynchronous, active high
        clear    : in  std_logic;  -- synchronous: empty the FIFO (arming)
        wr_en    : in  std_logic;
        wr_data  : in  word_t;
        rd_en    : in  std_logic;  -- pop the head word (only when level > 0)
        head     : out word_t;     -- the head word, valid while level > 0
        level    : out unsigned(bits_for(DEPTH) - 1 downto 0);
        empty    : out std_logic;  -- level = 0
        full     : out std_logic;  -- level = DEPTH
        almost_full : out std_logic  -- level >= DEPTH - 1
    );
end entity;

architecture rtl of orbitrig_word_fifo is

    subtype index_t is natural range 0 to DEPTH - 1;
    subtype level_t is unsigned(bits_for(DEPTH) - 1 downto 0);
    type ram_t is array (0 to DEPTH - 1) of word_t;

    function next_index(i : index_t) return index_t is
    begin
        if i = DEPTH - 1 then
            return 0;
        end if;
        return i + 1;
    end function;

    signal ram        : ram_t := (others => (others => '0'));
    signal ram_q      : word_t := (others => '0');
    signal bypass_q   : word_t := (others => '0');
    signal use_bypass : std_logic := '0';
    signal rd_ptr     : index_t := 0;
    signal wr_ptr     : index_t := 0;
    signal occupancy  : level_t := (others => '0');
    -- occupancy = 0, 1, DEPTH - 1, DEPTH
    signal is_0 : std_logic := '1';
    signal is_1, is_dm1, is_d : std_logic := '0';
    signal grow, shrink : std_logic;   -- the occupancy goes up / down by one

    signal rd_addr    : index_t;
    signal empty_after_pop : boolean;

    function equals(v : level_t; n : natural) return std_logic is
    begin
        if v = to_unsigned(n, v'length) then
            return '1';
        end if;
        return '0';
    end function;

begin

    rd_addr <= next_index(rd_ptr) when rd_en = '1' else rd_ptr;
    empty_after_pop <= is_0 = '1' or (is_1 = '1' and rd_en = '1');
    grow <= wr_en and not rd_en;
    shrink <= rd_en and not wr_en;

    head <= bypass_q when use_bypass = '1' else ram_q;
    level <= occupancy;
    empty <= is_0;
    full <= is_d;
    almost_full <= is_dm1 or is_d;

    storage : process (clk)
    begin
        if rising_edge(clk) then
            if wr_en = '1' then
                ram(wr_ptr) <= wr_data;
            end if;
            ram_q <= ram(rd_addr);
            bypass_q <= wr_data;
        end if;
    end process;

    control : process (clk, reset)
    begin
        if reset = '1' then
            rd_ptr <= 0;
            wr_ptr <= 0;
            occupancy <= (others => '0');
            use_bypass <= '0';
            is_0 <= '1';
            is_1 <= '0';
            is_dm1 <= '0';
            is_d <= '0';
        elsif rising_edge(clk) then
            if clear = '1' then
                rd_ptr <= 0;
                wr_ptr <= 0;
                occupancy <= (others => '0');
                use_bypass <= '0';
                is_0 <= '1';
                is_1 <= '0';
                is_dm1 <= '0';
                is_d <= '0';
            else
                -- the flags of the next occupancy, from those of this one (DEPTH >= 2)
                is_0 <= (is_0 and not grow) or (is_1 and shrink);
                is_1 <= (is_1 and not grow and not shrink) or (is_0 and grow)
                        or (equals(occupancy, 2) and shrink);
                is_dm1 <= (is_dm1 and not grow and not shrink) or (is_d and shrink)
                          or (equals(occupancy, DEPTH - 2) and grow);
                is_d <= (is_d and not shrink) or (is_dm1 and grow);
                if rd_en = '1' then
                    rd_ptr <= next_index(rd_ptr);
                end if;
                if wr_en = '1' then
                    wr_ptr <= next_index(wr_ptr);
                end if;
                if wr_en = '1' and rd_en = '0' then
                    occupancy <= occupancy + 1;
                elsif wr_en = '0' and rd_en = '1' then
                    occupancy <= occupancy - 1;
                end if;
                use_bypass <= '1' when wr_en = '1' and empty_after_pop else '0';
            end if;
        end if;
    end process;

end architecture;
