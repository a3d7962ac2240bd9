import asyncio
import time

from distributed.comm import connect


async def probe(addr):
    comm = await asyncio.wait_for(connect(addr, timeout=5), 8)
    await comm.close()
t=time.time()
try:
    asyncio.run(probe("tcp://127.0.0.1:8799"))
    print("ok")
except BaseException as e:
    print(type(e).__name__, e)
print(time.time()-t)
